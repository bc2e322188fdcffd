"""Compiled controller laws and reference evaluation, shared by the controller objects
and the closed loop.

Every built-in controller is the composite ``tau = sat(tau_slow + tau_fast)``: a slow law
(one of the codes below) plus an optional fast state feedback on the deviations of the
flexible states from their quasi-steady values.  Parameters travel in a flat float array
``cp`` (indices ``CP_*``), the controller's memory in ``cs`` (indices ``CS_*``).

The small helpers are inlined into their callers (``inline="always"``): each separately
compiled numba function is its own LLVM library, compiled and linked again into every
caller, which cost about a second of the cold ``flexarm reproduce``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .. import _jit  # noqa: F401  (sets the cache folder before any @njit)

REF_NONE, REF_SINE, REF_QUINTIC, REF_TABLE = range(4)

# slow-law codes
SLOW_NONE, SLOW_OPENLOOP, SLOW_SMC, SLOW_FSMC, SLOW_PD, SLOW_CT = range(6)

(CP_CODE, CP_LAMBDA, CP_RHO, CP_PHI, CP_MS, CP_N, CP_KS, CP_KDS, CP_KU, CP_DEFUZZ,
 CP_INTERP, CP_GAMMA, CP_RHOMIN, CP_RHOMAX, CP_KP, CP_KD, CP_FF, CP_TAUMAX, CP_FAST,
 CP_I0, CP_KGEAR, CP_JM, CP_TS, CP_RHO0, CP_TNORM, CP_DSPOLE) = range(26)
CP_SIZE = 26

CS_SPREV, CS_HASPREV, CS_RHOHAT, CS_TAU, CS_TAUSLOW, CS_S, CS_DS, CS_DRHO, CS_DSF = range(9)
CS_SIZE = 9
# the controller's dynamic memory (read back at the next sample); the other CS_ entries are
# flags or records of the last step.  Used by flexarm.control.analysis to linearise a law.
CS_MEMORY = np.array([CS_SPREV, CS_RHOHAT, CS_DSF], dtype=np.int64)

DEFUZZ_WAVG, DEFUZZ_CENTROID = 0, 1
INTERP_ADDITIVE, INTERP_ADAPTIVE = 0, 1
TNORM_MIN, TNORM_PROD = 0, 1

# The paper's rule table (R1..R9): row = s in (N, Z, P), column = ds in (N, Z, P),
# entry = output set index in (NB, NM, NS, ZE, PS, PM, PB) = 0..6.
RULES = np.array([[6, 5, 4],   # s N: ds N -> PB, ds Z -> PM, ds P -> PS
                  [4, 3, 2],   # s Z: ds N -> PS, ds Z -> ZE, ds P -> NS
                  [2, 1, 0]],  # s P: ds N -> NS, ds Z -> NM, ds P -> NB
                 dtype=np.int64)
S_UNIVERSE = 2.0
DS_UNIVERSE = 4.0
OUT_UNIVERSE = 2.0
OUT_CENTRES = np.linspace(-OUT_UNIVERSE, OUT_UNIVERSE, 7)
OUT_HALF_WIDTH = 2.0 * OUT_UNIVERSE / 6.0


@njit(cache=True, inline="always")
def _nzp(x, u, mu):
    """Memberships of N, Z, P: triangles (-u,-u,0), (-u,0,u), (0,u,u); x saturated to [-u,u]."""
    if x > u:
        x = u
    elif x < -u:
        x = -u
    mu[0] = max(0.0, -x / u)
    mu[1] = max(0.0, 1.0 - abs(x) / u)
    mu[2] = max(0.0, x / u)


@njit(cache=True)
def fuzzy_output(sn, dsn, defuzz, tnorm, grid, rules, centres, half_width):
    """Delta rho of the 9-rule table for normalised inputs (s, ds).

    ``defuzz`` 0: weighted average of the output-set centres by rule strength (the
    paper's eq. 25 read literally); 1: centroid (centre of area) of the max-aggregated,
    strength-clipped output sets, on the sampled universe ``grid``, integrated exactly
    for the piecewise-linear interpolant (as ``skfuzzy.defuzz(..., 'centroid')`` does on the
    same grid).  ``tnorm`` 0 = min.
    """
    ms = np.empty(3)
    md = np.empty(3)
    _nzp(sn, S_UNIVERSE, ms)
    _nzp(dsn, DS_UNIVERSE, md)
    if defuzz == DEFUZZ_WAVG:
        num = 0.0
        den = 0.0
        for i in range(3):
            for j in range(3):
                w = min(ms[i], md[j]) if tnorm == TNORM_MIN else ms[i] * md[j]
                num += w * centres[rules[i, j]]
                den += w
        return num / den
    strength = np.zeros(7)
    for i in range(3):
        for j in range(3):
            w = min(ms[i], md[j]) if tnorm == TNORM_MIN else ms[i] * md[j]
            k = rules[i, j]
            if w > strength[k]:
                strength[k] = w
    lo = centres[0]
    hi = centres[6]
    area = 0.0
    moment = 0.0
    xp = 0.0
    yp = 0.0
    for g in range(grid.shape[0]):
        xg = grid[g]
        yg = 0.0
        for k in range(7):
            if strength[k] > 0.0:
                m = 1.0 - abs(xg - centres[k]) / half_width
                if (k == 0 and xg <= lo) or (k == 6 and xg >= hi):
                    m = 1.0
                if m > 0.0:
                    v = min(m, strength[k])
                    if v > yg:
                        yg = v
        if g > 0:
            dx = xg - xp
            area += 0.5 * dx * (yp + yg)
            moment += dx / 6.0 * (xp * (2.0 * yp + yg) + xg * (yp + 2.0 * yg))
        xp = xg
        yp = yg
    if area <= 0.0:
        return 0.0
    return moment / area


@njit(cache=True, inline="always")
def _sat(x, limit):
    if limit > 0.0:
        if x > limit:
            return limit
        if x < -limit:
            return -limit
    return x


@njit(cache=True, inline="always")
def _sgn(s, phi):
    """sgn(s), or its boundary-layer version sat(s/phi) when phi > 0."""
    if phi > 0.0:
        v = s / phi
        if v > 1.0:
            return 1.0
        if v < -1.0:
            return -1.0
        return v
    if s > 0.0:
        return 1.0
    if s < 0.0:
        return -1.0
    return 0.0


@njit(cache=True, inline="always")
def last_knot_at_or_before(tab, t):
    """Largest k with tab[k, 0] <= t (tab[0, 0] <= t assumed), by bisection.

    np.searchsorted(side="right") - 1, written out: numba's searchsorted costs about 1 s
    of cold compile in each kernel that uses it.
    """
    lo = 0
    hi = tab.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if tab[mid, 0] <= t:
            lo = mid + 1
        else:
            hi = mid
    return lo - 1


@njit(cache=True)
def reference_value(t, rp, rtab, out):
    """Joint-angle reference and its first two derivatives at t.

    rp = [kind, a, b, c, d]: sine a sin(2 pi b t + c) + d; quintic from a to b starting
    at c lasting d; table: linear interpolation of rtab columns (t, r, dr, ddr), held
    past its end, or with a period a > 0 repeating its last period.
    """
    kind = int(rp[0])
    if kind == REF_SINE:
        w = 2.0 * np.pi * rp[2]
        out[0] = rp[1] * np.sin(w * t + rp[3]) + rp[4]
        out[1] = rp[1] * w * np.cos(w * t + rp[3])
        out[2] = -rp[1] * w * w * np.sin(w * t + rp[3])
    elif kind == REF_QUINTIC:
        T = rp[4]
        tau = (t - rp[3]) / T
        if tau <= 0.0:
            tau = 0.0
        elif tau >= 1.0:
            tau = 1.0
        d = rp[2] - rp[1]
        out[0] = rp[1] + d * (10.0 * tau**3 - 15.0 * tau**4 + 6.0 * tau**5)
        if tau <= 0.0 or tau >= 1.0:
            out[1] = 0.0
            out[2] = 0.0
        else:
            out[1] = d / T * (30.0 * tau**2 - 60.0 * tau**3 + 30.0 * tau**4)
            out[2] = d / T**2 * (60.0 * tau - 180.0 * tau**2 + 120.0 * tau**3)
    elif kind == REF_TABLE:
        m = rtab.shape[0]
        if rp[1] > 0.0 and t > rtab[m - 1, 0]:
            # a periodic reference (rp[1] its period) repeats the table's last period
            t = rtab[m - 1, 0] - rp[1] + (t - rtab[m - 1, 0]) % rp[1]
        if t <= rtab[0, 0]:
            k = 0
            f = 0.0
        elif t >= rtab[m - 1, 0]:
            k = m - 2
            f = 1.0
        else:
            k = last_knot_at_or_before(rtab, t)
            f = (t - rtab[k, 0]) / (rtab[k + 1, 0] - rtab[k, 0])
        for c in range(3):
            out[c] = (1.0 - f) * rtab[k, c + 1] + f * rtab[k + 1, c + 1]
    else:
        out[0] = 0.0
        out[1] = 0.0
        out[2] = 0.0


@njit(cache=True, inline="always")
def _table_value(tab, t):
    """Zero-order hold lookup of column 1 of a (m, 2) table sorted by column 0."""
    m = tab.shape[0]
    if m == 0:
        return 0.0
    if t < tab[0, 0]:
        return 0.0
    return tab[last_knot_at_or_before(tab, t), 1]


@njit(cache=True, inline="always")
def slow_law(t, y, r, dr, ddr, cp, cs, tab, grid, rules, centres, half_width, nd):
    """Torque of the slow (rigid-body) law from the joint angle and rate in y."""
    code = int(cp[CP_CODE])
    if code == SLOW_NONE:
        return 0.0
    if code == SLOW_OPENLOOP:
        return _table_value(tab, t)
    e = y[1] - r
    de = y[nd + 1] - dr
    ms = cp[CP_MS]
    N = cp[CP_N]
    if code == SLOW_PD:
        tau = -(cp[CP_KP] * e + cp[CP_KD] * de)
        if cp[CP_FF] != 0.0:
            tau += ms * ddr
        return tau / N
    if code == SLOW_CT:
        return ms / N * (ddr - cp[CP_KD] * de - cp[CP_KP] * e)
    lam = cp[CP_LAMBDA]
    s = de + lam * e
    cs[CS_S] = s
    if code == SLOW_SMC:
        sw = -cp[CP_RHO] * _sgn(s, cp[CP_PHI])
    else:  # fuzzy SMC
        if cs[CS_HASPREV] != 0.0:
            ds = (s - cs[CS_SPREV]) / cp[CP_TS]
            # optional first-order low-pass of the difference, pole a = exp(-w_c Ts): on a
            # flexible plant the raw difference of the hub rate carries the gear mode
            a = cp[CP_DSPOLE]
            if a > 0.0:
                ds = a * cs[CS_DSF] + (1.0 - a) * ds
        else:
            ds = 0.0
        cs[CS_DSF] = ds
        cs[CS_DS] = ds
        drho = fuzzy_output(cp[CP_KS] * s, cp[CP_KDS] * ds, int(cp[CP_DEFUZZ]),
                            int(cp[CP_TNORM]), grid, rules, centres, half_width)
        cs[CS_DRHO] = drho
        if int(cp[CP_INTERP]) == INTERP_ADDITIVE:
            # -rho sgn(s) + k_u Delta_rho  ==  rho_hat = rho - sgn(s) k_u Delta_rho
            sw = -cp[CP_RHO] * _sgn(s, cp[CP_PHI]) + cp[CP_KU] * drho
        else:
            # gain adaptation: d rho_hat/dt = -gamma sgn(s) Delta_rho, kept in [min, max]
            rh = cs[CS_RHOHAT] - cp[CP_GAMMA] * _sgn(s, 0.0) * drho * cp[CP_TS]
            rh = min(max(rh, cp[CP_RHOMIN]), cp[CP_RHOMAX])
            cs[CS_RHOHAT] = rh
            sw = -rh * _sgn(s, cp[CP_PHI])
        cs[CS_SPREV] = s
        cs[CS_HASPREV] = 1.0
    return ms / N * (ddr - lam * de + sw)


@njit(cache=True)
def control_step(t, y, r, dr, ddr, cp, cs, kf, aq, tab, grid, rules, centres, half_width):
    """Composite motor torque tau = sat(tau_slow + tau_fast) for measurement y."""
    n = aq.shape[0]
    nd = n + 2
    tau_s = slow_law(t, y, r, dr, ddr, cp, cs, tab, grid, rules, centres, half_width, nd)
    tau = tau_s
    if cp[CP_FAST] != 0.0:
        N = cp[CP_N]
        acc = N * tau_s / cp[CP_MS]                 # slow-model acceleration
        dbar = N * tau_s * cp[CP_I0] / (cp[CP_MS] * cp[CP_KGEAR])  # eq. 15
        tf = 0.0
        for i in range(n):
            tf -= kf[i] * (y[2 + i] - aq[i] * acc)   # q - q_bar, eq. 16
            tf -= kf[n + i] * y[nd + 2 + i]
        delta = y[0] / N - y[1]
        ddelta = y[nd] / N - y[nd + 1]
        tf -= kf[2 * n] * (delta - dbar) + kf[2 * n + 1] * ddelta
        tau += tf
    tau = _sat(tau, cp[CP_TAUMAX])
    cs[CS_TAU] = tau
    cs[CS_TAUSLOW] = tau_s
    return tau


# --- the measurement gate and the safe stop (flexarm.control.faults) -----------------
# per-channel gate settings, gate[i, GC_*]
# (GC_PRED: whether row i of Pz predicts the channel, else its last accepted deviation)
# (GC_ORDER: the jump test on the first (1) or the second (2) difference of the reading)
GC_RANGE, GC_JUMP, GC_STUCK_N, GC_STUCK_MOTION, GC_ENCODER, GC_PRED, GC_ORDER = range(7)
GC_SIZE = 7
# global settings, gpar[GP_*]: the table past its end (0 hold, P > 0 wrap the last P rows),
# samples without a valid encoder before the stop, samples of the stop's torque ramp,
# samples of jump rejections after which a channel is believed again, whether the gate
# runs at all (not for the ideal full state, which no rig reads)
GP_PERIOD, GP_STOP_N, GP_RAMP_N, GP_REACQ_N, GP_ON = range(5)
# the friction compensation (flexarm.control.friction): the bound friction_max (0: off),
# the estimator's forgetting factor, the disturbance class's frequency, and the initial
# variances of the friction level and of the disturbance's two quadratures
GP_FMAX, GP_FLAMBDA, GP_FOMEGA, GP_FP0, GP_FP0E = range(5, 10)
# the stuck motor at rest (flexarm.control.friction): the block's first disturbance state
# and their number (0: none), its first integral state and their number, the motor
# encoder's channel (-1: none), the samples it must stand still, the sample time
GP_D0, GP_DN, GP_Z0, GP_ZN, GP_MENC, GP_STILL_N, GP_TS, GP_FTRUST = range(10, 18)
# online payload identification (flexarm.control.payload): the family's members (0: off),
# the first member's payload and the members' spacing (kg), the strain gauge's and the
# accelerometer's channels and their measurement errors, the forgetting factor, the
# starting estimate and its variance, the torque table's first family column, and the
# samples the estimate is logged for
(GP_PAY_N, GP_PAY_LO, GP_PAY_DM, GP_PAY_CS, GP_PAY_CA, GP_PAY_SS, GP_PAY_SA, GP_PAY_LAM,
 GP_PAY_M0, GP_PAY_P0, GP_PAY_COL, GP_PAY_LOG) = range(18, 30)
# the adaptation onto the identified payload's plan (flexarm.control.payload_adaptation):
# the plans' members (0: off), the switch sample, the torque table's first plan column,
# the channels (each member's columns: its torque change, then its reference
# measurement's change per channel), the design range, and from GP_AD_MASS and GP_AD_SEG
# the members' payloads and segments (AD_MAX slots each)
AD_MAX = 64
(GP_AD_N, GP_AD_K, GP_AD_COL, GP_AD_NZ, GP_AD_LO, GP_AD_HI) = range(30, 36)
GP_AD_MASS = 36
GP_AD_SEG = GP_AD_MASS + AD_MAX
# the planned stop on friction (flexarm.control.friction_stop): where its parameters
# start in gpar (after GP_SIZE; 0: off) and its state in st
GP_SP = GP_AD_SEG + AD_MAX
GP_SP_ST = GP_SP + 1
GP_SIZE = GP_SP_ST + 1
# the planned stop's parameters, gpar[GP_SP + SP_*]: the chain's modes, the modes a
# round cancels, its steps and their spacing (samples), the settle time (s), the motor's
# inertia, the gear ratio, the chain channels' number, the motor encoder's channel, the
# chain channels (SP_CHMAX slots), the first round's wait (samples), and the offsets of
# the arrays that follow (frequencies, shifts, to_modal, Ad, B0, B1, C, D, R, Q, P0,
# gains)
(SP_M, SP_NC, SP_STEPS, SP_SPACING, SP_SETTLE, SP_J, SP_N, SP_NCH, SP_MENC) = range(9)
SP_CHMAX = 3
SP_CH = 9
SP_WAIT = SP_CH + SP_CHMAX
(SP_OW, SP_OP, SP_OTM, SP_OAD, SP_OB0, SP_OB1, SP_OC, SP_OD, SP_OR, SP_OQ, SP_OP0,
 SP_OG) = range(SP_WAIT + 1, SP_WAIT + 13)
SP_HEAD = SP_OG + 1
# its state, st[GP_SP_ST + SS_*]: the phase (SS_IDLE, SS_OBSERVING), whether the plan
# has moved since the last rest, the rest's start, the motor's last reading (rad), the
# rounds begun since the reset, the next step of the round, when the next round may
# begin, the round's start, the hub's rest theta_M / N with the steps so far, a step in
# progress (its start, requested motor step, pulse, the encoder at its start and its
# last reading, the samples it has stood still), the hold (on, a, b), the levels per
# direction, the pulses made, the target; from SS_HEAD the round's phasors (a, b: SS_M
# each), the chain observer's state (the chain's 2 m, then the hub's offset) and its
# covariance
(SS_PHASE, SS_MOVED, SS_TREST, SS_THM, SS_ROUND, SS_J, SS_NEXT, SS_T0, SS_TOTAL, SS_PEND,
 SS_TP, SS_DREQ, SS_PULSE, SS_ZSTART, SS_ZLAST, SS_STILL, SS_HOLD, SS_HA, SS_HB, SS_LEVP,
 SS_LEVN, SS_NPULSE, SS_TARGET) = range(23)
SS_HEAD = 24
SS_IDLE, SS_OBSERVING = 0.0, 1.0
#: members per interpolation of the plans (Lagrange, cubic), and how far past a segment's
#: end member next to another segment an estimate is still that segment's (a fraction of
#: the spacing there: the estimate errs by 0.01-0.06 g near the resonance, the spacing is
#: 3.1 g for Table I)
AD_STENCIL = 4
AD_EXTRAPOLATION = 0.25
# per-channel gate memory, gs[i, GS_*]
(GS_LAST, GS_SAME, GS_MOTION, GS_REJ, GS_E, GS_ZREF, GS_SEEN, GS_ZACC, GS_ANCHOR,
 GS_ZACC2) = range(10)
GS_SIZE = 10
# the controller's status, st[ST_*]
(ST_STATE, ST_REASON, ST_CHANNEL, ST_TIME, ST_REJECTED, ST_NOENC, ST_K0, ST_TAU0,
 ST_LASTTAU) = range(9)
# the friction estimate in use, the estimator's parameters (friction level, disturbance
# quadratures) and their covariance (3 x 3, row-major)
ST_FHAT, ST_FTH, ST_FP = 9, 10, 13
# the motor encoder's last reading and the samples it has stood still; the samples spent
# stuck at rest
ST_ZLAST, ST_STILL, ST_STUCK = 22, 23, 24
# the payload identifier: its fit (kg, extrapolated past the family's ends), the fit's
# variance, and its residuals' forgotten power and count; after ST_SIZE, with
# GP_PAY_LOG > 0, its estimate and standard deviation per sample
ST_PAY_M, ST_PAY_P, ST_PAY_R2, ST_PAY_NN = 25, 26, 27, 28
# the adaptation: its state (AD_*), the estimate it switched at, the stencil's first
# member and size, its weights (AD_STENCIL)
ST_AD_STATE, ST_AD_M, ST_AD_J0, ST_AD_NW, ST_AD_W = 29, 30, 31, 32, 33
ST_SIZE = ST_AD_W + AD_STENCIL
AD_PENDING, AD_ADAPTED, AD_OUTSIDE, AD_BETWEEN = 0, 1, 2, 3
STATE_OK, STATE_DEGRADED, STATE_STOPPED = 0, 1, 2
(REASON_NONE, REASON_NONFINITE, REASON_RANGE, REASON_JUMP, REASON_STUCK, REASON_NO_ENCODER,
 REASON_TORQUE) = range(7)


@njit(cache=True, inline="always")
def friction_update(t, s, y, gpar, st, lam):
    """One step of the friction level's recursive least squares (flexarm.control.friction):
    the torque y the controller adds to its table, regressed on the planned direction s
    and the disturbance class's two quadratures, with the forgetting factor ``lam``; the
    level in use is the estimate clipped to [0, friction_max]."""
    om = gpar[GP_FOMEGA] * t
    p0 = s
    p1 = np.sin(om)
    p2 = np.cos(om)
    o = ST_FP
    # P phi and phi^T P phi
    a0 = st[o] * p0 + st[o + 1] * p1 + st[o + 2] * p2
    a1 = st[o + 3] * p0 + st[o + 4] * p1 + st[o + 5] * p2
    a2 = st[o + 6] * p0 + st[o + 7] * p1 + st[o + 8] * p2
    den = lam + p0 * a0 + p1 * a1 + p2 * a2
    k0, k1, k2 = a0 / den, a1 / den, a2 / den
    r = y - (st[ST_FTH] * p0 + st[ST_FTH + 1] * p1 + st[ST_FTH + 2] * p2)
    st[ST_FTH] += k0 * r
    st[ST_FTH + 1] += k1 * r
    st[ST_FTH + 2] += k2 * r
    # P <- (P - K (P phi)^T) / lam, kept symmetric
    for i in range(3):
        ki = k0 if i == 0 else (k1 if i == 1 else k2)
        for j in range(i, 3):
            aj = a0 if j == 0 else (a1 if j == 1 else a2)
            v = (st[o + 3 * i + j] - ki * aj) / lam
            st[o + 3 * i + j] = v
            st[o + 3 * j + i] = v
    f = st[ST_FTH]
    st[ST_FHAT] = min(max(f, 0.0), gpar[GP_FMAX])


def friction_reset(gpar, st):
    """The friction estimator's start (flexarm.control.friction): the level and the
    disturbance's quadratures at zero, with their prior variances."""
    st[ST_FHAT:ST_PAY_M] = 0.0
    if gpar[GP_FMAX] > 0.0:
        st[ST_FP] = gpar[GP_FP0]
        st[ST_FP + 4] = st[ST_FP + 8] = gpar[GP_FP0E]


def payload_reset(gpar, st):
    """The payload identifier's start (flexarm.control.payload): the controller's model's
    payload, with its prior variance; an empty log."""
    st[ST_PAY_M:] = 0.0
    if gpar[GP_PAY_N] > 0.0:
        st[ST_PAY_M] = gpar[GP_PAY_M0]
        st[ST_PAY_P] = gpar[GP_PAY_P0]


@njit(cache=True)
def payload_std(P, r2, nn):
    """The payload fit's standard deviation (kg): its variance P scaled by the residuals'
    mean square r2 / nn where that exceeds the sensors' errors (1)."""
    s2 = r2 / nn if nn > 0.0 else 1.0
    return np.sqrt(P * max(1.0, s2))


@njit(cache=True)
def payload_outside(m, lo, hi, std):
    """Whether a payload fit m lies outside the design's range [lo, hi] by more than 1 %
    of its span and three standard deviations (flexarm.control.payload)."""
    tol = max(0.01 * (hi - lo), 3.0 * std)
    return bool(m < lo - tol or m > hi + tol)


@njit(cache=True, inline="always")
def payload_update(k, kz, work, zref, tff, gpar, st, learn):
    """One sample of the payload identifier (flexarm.control.payload.PayloadIdentifier,
    which this follows operation for operation): the gated strain and accelerometer
    readings against the family's predictions in the torque table's columns, a
    one-parameter recursive least squares on the bracket of the current fit; without
    ``learn`` the fit holds and is logged."""
    if not learn:
        _payload_log(k, gpar, st)
        return
    n_f = int(gpar[GP_PAY_N])
    lo = gpar[GP_PAY_LO]
    dm = gpar[GP_PAY_DM]
    col = int(gpar[GP_PAY_COL])
    lam = gpar[GP_PAY_LAM]
    m = st[ST_PAY_M]
    P = st[ST_PAY_P]
    r2 = st[ST_PAY_R2]
    nn = st[ST_PAY_NN]
    j = int(np.floor((m - lo) / dm))
    j = min(max(j, 0), n_f - 2)
    m_j = lo + j * dm
    for c in range(2):
        ch = int(gpar[GP_PAY_CS + c])
        zc = work[ch] + zref[kz, ch]
        if not np.isfinite(zc):
            continue
        z0 = tff[k, col + 2 * j + c]
        S = (tff[k, col + 2 * (j + 1) + c] - z0) / dm
        sig = gpar[GP_PAY_SS + c]
        pred = z0 + (m - m_j) * S
        h = S / sig
        r = (zc - pred) / sig
        K = P * h / (lam + h * h * P)
        m += K * r
        P = (P - K * h * P) / lam
        e = r - h * K * r
        r2 = lam * r2 + e * e
        nn = lam * nn + 1.0
    st[ST_PAY_M] = m
    st[ST_PAY_P] = P
    st[ST_PAY_R2] = r2
    st[ST_PAY_NN] = nn
    _payload_log(k, gpar, st)


@njit(cache=True, inline="always")
def _payload_log(k, gpar, st):
    if k < gpar[GP_PAY_LOG]:
        lo = gpar[GP_PAY_LO]
        hi = lo + (gpar[GP_PAY_N] - 1.0) * gpar[GP_PAY_DM]
        st[ST_SIZE + 2 * k] = min(max(st[ST_PAY_M], lo), hi)
        st[ST_SIZE + 2 * k + 1] = payload_std(st[ST_PAY_P], st[ST_PAY_R2], st[ST_PAY_NN])


@njit(cache=True)
def adapt_stencil(masses, segments, m, w):
    """The plans' interpolation at payload m (flexarm.control.payload_adaptation.stencil):
    up to AD_STENCIL consecutive members of the segment that holds m, centred on m's
    interval as the segment allows, their Lagrange weights in ``w``; returns (first
    member, count), count 0 where no segment holds m.  A segment holds its span and,
    past an end member next to another segment, AD_EXTRAPOLATION of the spacing there."""
    M = masses.shape[0]
    for i in range(M - 1):
        if segments[i] != segments[i + 1]:
            continue
        lo_m = masses[i]
        hi_m = masses[i + 1]
        gap = AD_EXTRAPOLATION * (masses[i + 1] - masses[i])
        if i > 0 and segments[i - 1] != segments[i]:
            lo_m -= gap
        if i + 2 < M and segments[i + 2] != segments[i]:
            hi_m += gap
        if m < lo_m or m > hi_m:
            continue
        lo = i
        while lo > 0 and segments[lo - 1] == segments[i]:
            lo -= 1
        hi = i + 1
        while hi < M - 1 and segments[hi + 1] == segments[i]:
            hi += 1
        count = min(AD_STENCIL, hi - lo + 1)
        j0 = min(max(i - (count - 2) // 2, lo), hi - count + 1)
        for a in range(count):
            v = 1.0
            for b in range(count):
                if a != b:
                    v *= (m - masses[j0 + b]) / (masses[j0 + a] - masses[j0 + b])
            w[a] = v
        return j0, count
    return 0, 0


@njit(cache=True, inline="always")
def adapt_select(gpar, st, final):
    """The plans' members and weights at the identifier's fit now
    (flexarm.control.payload_adaptation): before the switch they follow the fit, and
    keep their last values where it cannot be interpolated; at the switch (``final``)
    they are kept for good, or, with the fit outside the design range (the identifier's
    own test, :func:`payload_outside`) or between segments, dropped (the nominal tables
    go on)."""
    m = st[ST_PAY_M]
    count = 0
    outside = payload_outside(m, gpar[GP_AD_LO], gpar[GP_AD_HI],
                              payload_std(st[ST_PAY_P], st[ST_PAY_R2], st[ST_PAY_NN]))
    if not outside:
        n = int(gpar[GP_AD_N])
        j0, count = adapt_stencil(gpar[GP_AD_MASS:GP_AD_MASS + n],
                                  gpar[GP_AD_SEG:GP_AD_SEG + n], m,
                                  st[ST_AD_W:ST_AD_W + AD_STENCIL])
        if count > 0:
            st[ST_AD_J0] = j0
            st[ST_AD_NW] = count
    if final:
        st[ST_AD_M] = m
        if count > 0:
            st[ST_AD_STATE] = AD_ADAPTED
        else:
            st[ST_AD_STATE] = AD_OUTSIDE if outside else AD_BETWEEN
            st[ST_AD_NW] = 0.0


@njit(cache=True, inline="always")
def adapt_value(kk, offset, tff, gpar, st):
    """The adapted plan's change at table row kk: the torque's (offset 0) or channel
    i's reference measurement's (offset 1 + i), weighted over the stencil."""
    stride = 1 + int(gpar[GP_AD_NZ])
    col = int(gpar[GP_AD_COL]) + offset
    j0 = int(st[ST_AD_J0])
    v = 0.0
    for a in range(int(st[ST_AD_NW])):
        v += st[ST_AD_W + a] * tff[kk, col + (j0 + a) * stride]
    return v


@njit(cache=True, inline="always")
def table_row(k, n, period):
    """Row of a per-sample table of n rows for sample k: k itself; past the end the last
    row (a hold), or with ``period`` P > 0 the last P rows repeated (a periodic
    reference)."""
    if k < n:
        return k
    if period > 0 and period <= n:
        return n - period + (k - n) % period
    return n - 1


@njit(cache=True, inline="always")
def _note(st, state, reason, channel, t):
    """Raise the status to ``state`` (never lower it); the first reason of a state is
    the one kept."""
    if state > st[ST_STATE]:
        st[ST_STATE] = state
        st[ST_REASON] = reason
        st[ST_CHANNEL] = channel
        st[ST_TIME] = t


@njit(cache=True, inline="always")
def gate_measurement(t, z, zref, kz, gate, gpar, Pz, xc, gs, st, e):
    """The validity gate (:mod:`flexarm.control.faults`): e[i] = z[i] - zref[i] for an
    accepted sample, else the prediction of that deviation (row i of Pz on (xc, the
    accepted deviations), or the last accepted deviation).  A sample is rejected when it
    is non-finite, beyond the channel's range, stuck (bit-identical for GC_STUCK_N
    samples while its reference moved by more than GC_STUCK_MOTION; the deviation it had
    when it first read that value is then the one held), or off its extrapolation from
    the last accepted readings (constant, or with GC_ORDER 2 linear) by more than
    GC_JUMP g^order, g the samples since (for at most GP_REACQ_N samples in a row: a
    change that lasts is believed).  Returns whether an encoder sample was accepted
    (True if the set has no encoder)."""
    nz = z.shape[0]
    m = xc.shape[0]
    enc_ok = False
    has_enc = False
    for i in range(nz):
        zi = z[i]
        zr = zref[kz, i] if kz >= 0 else 0.0
        reason = REASON_NONE
        if not np.isfinite(zi):
            reason = REASON_NONFINITE
        elif abs(zi) > gate[i, GC_RANGE]:
            reason = REASON_RANGE
        else:
            if gs[i, GS_SEEN] != 0.0 and zi == gs[i, GS_LAST]:
                gs[i, GS_SAME] += 1.0
                gs[i, GS_MOTION] += abs(zr - gs[i, GS_ZREF])
            else:
                gs[i, GS_SAME] = 0.0
                gs[i, GS_MOTION] = 0.0
                gs[i, GS_ANCHOR] = zi - zr
            gs[i, GS_LAST] = zi
            if gs[i, GS_SAME] >= gate[i, GC_STUCK_N] and \
                    gs[i, GS_MOTION] > gate[i, GC_STUCK_MOTION]:
                reason = REASON_STUCK
                gs[i, GS_E] = gs[i, GS_ANCHOR]
            elif gs[i, GS_SEEN] >= gate[i, GC_ORDER] and gs[i, GS_REJ] < gpar[GP_REACQ_N]:
                # the reading against its extrapolation from the last accepted one (two)
                g = 1.0 + gs[i, GS_REJ]
                if gate[i, GC_ORDER] == 2.0:
                    dev = zi - gs[i, GS_ZACC] - g * (gs[i, GS_ZACC] - gs[i, GS_ZACC2])
                    bound = gate[i, GC_JUMP] * g * g
                else:
                    dev = zi - gs[i, GS_ZACC]
                    bound = gate[i, GC_JUMP] * g
                if abs(dev) > bound:
                    reason = REASON_JUMP
        gs[i, GS_ZREF] = zr
        if reason == REASON_NONE:
            e[i] = zi - zr
            gs[i, GS_E] = e[i]
            # the previous accepted reading, stepped to one sample before this one
            gs[i, GS_ZACC2] = zi - (zi - gs[i, GS_ZACC]) / (1.0 + gs[i, GS_REJ]) \
                if gs[i, GS_SEEN] > 0.0 else zi
            gs[i, GS_ZACC] = zi
            gs[i, GS_REJ] = 0.0
            if gs[i, GS_SEEN] < 2.0:
                gs[i, GS_SEEN] += 1.0
        else:
            gs[i, GS_REJ] += 1.0
            st[ST_REJECTED] += 1.0
            _note(st, STATE_DEGRADED, reason, i, t)
        if gate[i, GC_ENCODER] != 0.0:
            has_enc = True
            if reason == REASON_NONE:
                enc_ok = True
    # the rejected channels' predictions: Pz's row on the block state and on the
    # channels accepted this sample; the last accepted deviation where a row needs a
    # channel that was rejected too
    for i in range(nz):
        if gs[i, GS_REJ] == 0.0:
            continue
        pred = gs[i, GS_E]
        if gate[i, GC_PRED] != 0.0:
            v = 0.0
            ok = True
            for j in range(m):
                v += Pz[i, j] * xc[j]
            for j in range(nz):
                if Pz[i, m + j] != 0.0:
                    if gs[j, GS_REJ] != 0.0:
                        ok = False
                    else:
                        v += Pz[i, m + j] * e[j]
            if ok:
                pred = v
        e[i] = pred
    return enc_ok or not has_enc


@njit(cache=True, inline="always")
def stop_torque(k, gpar, st):
    """The safe stop's torque at sample k: a linear ramp from the last torque commanded
    to zero over GP_RAMP_N samples, then zero."""
    n = gpar[GP_RAMP_N]
    j = k - st[ST_K0]
    if n > 0.0 and j < n:
        return st[ST_TAU0] * (1.0 - j / n)
    return 0.0


@njit(cache=True, inline="always")
def _stop(t, k, reason, gpar, st):
    _note(st, STATE_STOPPED, reason, -1, t)
    st[ST_K0] = k
    st[ST_TAU0] = st[ST_LASTTAU]
    return stop_torque(k, gpar, st)


@njit(cache=True)
def block_step(t, k, z, y, r, dr, ddr, cp, cs, kf, aq, tab, grid, rules, centres, half_width,
               Ac, Bc, Bw, Cc, Dc, xc, tff, zref, xref, taumax, gate, gpar, Pz, gs, st,
               work):
    """One sample of the block controller: feedforward + linear block + nonlinear law.

    ``tau = sat(tau_ff[k] + v_0 + law(y_law))``, where the linear block (any discrete LTI
    system, state ``xc``) reads the measurement's deviation from the reference,
    ``e = z - zref[k]``, and the torque it commanded last, ``w = tau - tau_ff[k]`` (for
    an observer that must know the saturated torque):

        v = Cc xc + Dc e,        xc <- Ac xc + Bc e + Bw w .

    Row 0 of v is a torque (N m); further rows, if any, are a state estimate's deviation
    from the reference state, and the law then reads ``y_law = xref[k] + v[1:]``; without
    them it reads ``y``, the measured state (ideal measurement).  The law is
    :func:`control_step` (code ``SLOW_NONE`` for none).  Past their end the tables
    hold their last row, or repeat their last ``gpar[GP_PERIOD]`` rows (:func:`table_row`);
    an empty ``tff`` is zero feedforward.  ``taumax`` > 0 limits the total.

    Every sample first passes :func:`gate_measurement` (``gate``, ``gpar``, ``Pz``; memory
    ``gs``): a rejected channel is replaced by its prediction, so that nothing non-finite
    reaches the block's state.  Without a valid encoder sample for ``gpar[GP_STOP_N]``
    samples, or on a non-finite torque, the controller stops (:func:`stop_torque`) and
    stays stopped until reset; ``st`` holds the status.
    ``work``: scratch of at least ``len(e) + len(v) + len(xc) + len(y)``.
    """
    nz = z.shape[0]
    m = xc.shape[0]
    nv = Cc.shape[0]
    ns = y.shape[0]
    o_v = nz
    o_x = nz + nv
    o_y = o_x + m
    period = int(gpar[GP_PERIOD])
    kk = table_row(k, tff.shape[0], period) if tff.shape[0] > 0 else -1
    tau_ff = tff[kk, 0] if kk >= 0 else 0.0
    adapting = False
    if gpar[GP_AD_N] > 0.0 and kk >= 0:
        if st[ST_AD_STATE] == AD_PENDING:
            adapt_select(gpar, st, k >= gpar[GP_AD_K])
        if st[ST_AD_NW] > 0.0:
            adapting = True
            tau_ff += adapt_value(kk, 0, tff, gpar, st)
    # the friction feedforward: the estimated level along the planned motion's direction
    s_f = tff[kk, 1] if kk >= 0 else 0.0
    f_ff = st[ST_FHAT] * s_f
    kz = table_row(k, zref.shape[0], period) if zref.shape[0] > 0 else -1
    if st[ST_STATE] == STATE_STOPPED:
        return stop_torque(k, gpar, st)
    if gpar[GP_ON] == 0.0:
        for i in range(nz):
            work[i] = z[i] - (zref[kz, i] if kz >= 0 else 0.0)
    elif gate_measurement(t, z, zref, kz, gate, gpar, Pz, xc, gs, st, work):
        st[ST_NOENC] = 0.0
    else:
        st[ST_NOENC] += 1.0
        if gpar[GP_STOP_N] > 0.0 and st[ST_NOENC] >= gpar[GP_STOP_N]:
            return _stop(t, k, REASON_NO_ENCODER, gpar, st)
    if adapting:
        # the adapted plan's reference: the deviation from it, not from the nominal's
        for i in range(nz):
            work[i] -= adapt_value(kk, 1 + i, tff, gpar, st)
    for i in range(nv):
        v = 0.0
        for j in range(m):
            v += Cc[i, j] * xc[j]
        for j in range(nz):
            v += Dc[i, j] * work[j]
        work[o_v + i] = v
    tau = tau_ff + f_ff
    if nv > 0:
        tau += work[o_v]
    if nv > 1:
        kx = table_row(k, xref.shape[0], period) if xref.shape[0] > 0 else -1
        for i in range(ns):
            work[o_y + i] = (xref[kx, i] if kx >= 0 else 0.0) + work[o_v + 1 + i]
        tau += control_step(t, work[o_y:o_y + ns], r, dr, ddr, cp, cs, kf, aq, tab, grid,
                            rules, centres, half_width)
    else:
        tau += control_step(t, y, r, dr, ddr, cp, cs, kf, aq, tab, grid, rules, centres,
                            half_width)
    # the torque the controller adds to its table, before the limit: the friction
    # estimator's data (the feedback of the block and of a law, and the friction term)
    y_f = tau - tau_ff
    holding = False
    if gpar[GP_SP] > 0.0 and kk >= 0:
        # the planned stop on friction: from its first pulse the hold replaces the
        # feedback (a stuck motor's feedback only winds up)
        holding, tau_stop = stop_step(t, z, work, zref, kz, s_f, taumax, gpar, st)
        if holding:
            tau = tau_ff + tau_stop
    tau = _sat(tau, taumax)
    if not np.isfinite(tau):
        return _stop(t, k, REASON_TORQUE, gpar, st)
    st[ST_LASTTAU] = tau
    # the block (an observer) is told the torque that reaches the arm after the friction
    # the feedforward expects: the estimator knows the friction enters at the motor
    w = tau - tau_ff - f_ff
    stuck = False
    if gpar[GP_DN] > 0.0:
        stuck = _stuck_at_rest(z, s_f, gpar, st)
        # while the stop holds, its pulses are not the disturbance's: the estimator
        # treats the motor as stuck, and the fit does not learn from them
        stuck = stuck or holding
    if gpar[GP_FMAX] > 0.0 and not stuck:
        # at rest the fit learns the disturbance alone, without forgetting (the level's
        # direction is not excited there, and must not wind up)
        friction_update(t, s_f, y_f, gpar, st,
                        gpar[GP_FLAMBDA] if s_f != 0.0 else 1.0)
    for i in range(m):
        a = Bw[i] * w
        for j in range(m):
            a += Ac[i, j] * xc[j]
        for j in range(nz):
            a += Bc[i, j] * work[j]
        work[o_x + i] = a
    if stuck:
        # the plan rests and the motor stands still: its friction takes up what the
        # motor gets, so the estimator must not integrate it: the disturbance states
        # follow the fitted model of the told class at the next sample
        # (flexarm.control.friction)
        # the integral keeps its value where the fit has found friction (above the level
        # it cannot tell from zero): a still motor is then held by friction, and
        # integrating its error winds the torque up to a breakaway
        if st[ST_FHAT] > gpar[GP_FTRUST]:
            z0, zn = int(gpar[GP_Z0]), int(gpar[GP_ZN])
            for i in range(z0, z0 + zn):
                work[o_x + i] = xc[i]
        _disturbance_prediction(t + gpar[GP_TS], gpar, st, work, o_x)
        st[ST_STUCK] += 1.0
    for i in range(m):
        xc[i] = work[o_x + i]
    if gpar[GP_PAY_N] > 0.0 and k < tff.shape[0] and kz == k:
        # the plan's first pass only: the family's beams follow the plan from rest; and
        # not after the switch onto an adapted plan, which they do not follow
        if adapting:
            # the identifier reads the gated readings themselves, not their deviation
            # from the adapted plan's reference
            for c in range(2):
                ch = int(gpar[GP_PAY_CS + c])
                work[ch] += adapt_value(kk, 1 + ch, tff, gpar, st)
        payload_update(k, kz, work, zref, tff, gpar, st,
                       gpar[GP_AD_N] == 0.0 or st[ST_AD_STATE] == AD_PENDING)
    return tau


@njit(cache=True, inline="always")
def _stuck_at_rest(z, s_f, gpar, st):
    """Whether the plan rests (no planned direction) and the motor encoder has read the
    same value for GP_STILL_N samples."""
    im = int(gpar[GP_MENC])
    if im < 0:
        return False
    zi = z[im]
    if zi == st[ST_ZLAST]:
        st[ST_STILL] += 1.0
    else:
        st[ST_STILL] = 0.0
    st[ST_ZLAST] = zi
    return s_f == 0.0 and st[ST_STILL] >= gpar[GP_STILL_N]


@njit(cache=True, inline="always")
def _disturbance_prediction(t, gpar, st, work, o_x):
    """The disturbance chain (torque and its derivatives) at t from the friction
    estimator's fit of the told class, -(a sin wt + b cos wt), into the block's new
    state."""
    w = gpar[GP_FOMEGA]
    a = st[ST_FTH + 1]
    b = st[ST_FTH + 2]
    c, s = np.cos(w * t), np.sin(w * t)
    # d^j/dt^j of -(a s + b c): the pair (s, c) turns by a quarter period per derivative
    ps, pc = -a, -b
    d0 = int(gpar[GP_D0])
    for j in range(int(gpar[GP_DN])):
        work[o_x + d0 + j] = ps * s + pc * c
        ps, pc = -w * pc, w * ps


# --- the planned stop on friction (flexarm.control.friction_stop) ---------------------
def stop_state_size(m):
    """The planned stop's state slots for a chain of m modes: the round's phasors, and the
    chain observer's state (the chain's 2 m and the hub's offset) and covariance."""
    n = 2 * m + 1
    return SS_HEAD + 2 * m + n + n * n


@njit(cache=True, inline="always")
def _stop_reading(i, work, zref, kz):
    """The gated reading of channel i: its deviation plus its reference."""
    return work[i] + (zref[kz, i] if kz >= 0 else 0.0)


@njit(cache=True, inline="always")
def _chain_slots(gpar):
    """Where the planned stop's parameters start in gpar (g0), its state in st (s0), the
    chain's modes m, the observer's state size n2 (the chain's 2 m and the hub's offset),
    and where its state (ox) and covariance (oP) lie in st."""
    g0 = int(gpar[GP_SP])
    s0 = int(gpar[GP_SP_ST])
    m = int(gpar[g0 + SP_M])
    n2 = 2 * m + 1
    ox = s0 + SS_HEAD + 2 * m
    return g0, s0, m, n2, ox, ox + n2


@njit(cache=True)
def _chain_start(thm, gpar, st):
    """The chain observer's start: the hub at the motor's rest theta_M / N, at rest, no
    offset, with the design's variances."""
    g0, s0, m, n2, ox, oP = _chain_slots(gpar)
    op0 = g0 + int(gpar[g0 + SP_OP0])
    for i in range(n2):
        st[ox + i] = 0.0
        for j in range(n2):
            st[oP + i * n2 + j] = gpar[op0 + i] if i == j else 0.0
    st[ox] = thm / gpar[g0 + SP_N]
    st[s0 + SS_THM] = thm


@njit(cache=True)
def _chain_update(thm, work, zref, kz, gpar, st):
    """One sample of the chain observer: predict with theta_M ramped from its last
    reading to thm, then correct with each chain channel in turn (their errors are
    independent, so this is the joint update)."""
    g0, s0, m, n2, ox, oP = _chain_slots(gpar)
    oA = g0 + int(gpar[g0 + SP_OAD])
    ob0 = g0 + int(gpar[g0 + SP_OB0])
    ob1 = g0 + int(gpar[g0 + SP_OB1])
    oQ = g0 + int(gpar[g0 + SP_OQ])
    oC = g0 + int(gpar[g0 + SP_OC])
    oD = g0 + int(gpar[g0 + SP_OD])
    oR = g0 + int(gpar[g0 + SP_OR])
    thm0 = st[s0 + SS_THM]
    x = np.empty(n2)
    for i in range(n2):
        v = gpar[ob0 + i] * thm0 + gpar[ob1 + i] * thm
        for j in range(n2):
            v += gpar[oA + i * n2 + j] * st[ox + j]
        x[i] = v
    # P <- Ad P Ad^T + Q
    AP = np.empty((n2, n2))
    for i in range(n2):
        for j in range(n2):
            v = 0.0
            for k in range(n2):
                v += gpar[oA + i * n2 + k] * st[oP + k * n2 + j]
            AP[i, j] = v
    P = np.empty((n2, n2))
    for i in range(n2):
        for j in range(n2):
            v = gpar[oQ + i * n2 + j]
            for k in range(n2):
                v += AP[i, k] * gpar[oA + j * n2 + k]
            P[i, j] = v
    hP = np.empty(n2)
    for c in range(int(gpar[g0 + SP_NCH])):
        ch = int(gpar[g0 + SP_CH + c])
        yc = _stop_reading(ch, work, zref, kz)
        if not np.isfinite(yc):
            continue
        r = yc - gpar[oD + c] * thm
        for i in range(n2):
            r -= gpar[oC + c * n2 + i] * x[i]
        for i in range(n2):
            v = 0.0
            for k in range(n2):
                v += gpar[oC + c * n2 + k] * P[k, i]
            hP[i] = v
        sv = gpar[oR + c]
        for i in range(n2):
            sv += hP[i] * gpar[oC + c * n2 + i]
        for i in range(n2):
            x[i] += hP[i] / sv * r
        for i in range(n2):
            for j in range(n2):
                P[i, j] -= hP[i] * hP[j] / sv
    for i in range(n2):
        st[ox + i] = x[i]
        for j in range(n2):
            st[oP + i * n2 + j] = P[i, j]
    st[s0 + SS_THM] = thm


@njit(cache=True)
def _round_start(t, gpar, st):
    """A round's start: the cancelled modes' phasors about the motor's rest, from the
    chain observer; the hub's rest so far."""
    g0, s0, m, _, ox, _ = _chain_slots(gpar)
    nc = int(gpar[g0 + SP_NC])
    otm = g0 + int(gpar[g0 + SP_OTM])
    ow = g0 + int(gpar[g0 + SP_OW])
    u = st[s0 + SS_THM] / gpar[g0 + SP_N]
    for i in range(nc):
        a = 0.0
        b = 0.0
        for j in range(m):
            y = st[ox + j] - (u if j == 0 else 0.0)
            a += gpar[otm + i * m + j] * y
            b += gpar[otm + i * m + j] * st[ox + m + j]
        st[s0 + SS_HEAD + i] = a
        st[s0 + SS_HEAD + m + i] = b / gpar[ow + i]
    st[s0 + SS_T0] = t
    # the hub's rest: the motor's, and the gear's kinematic offset the joint encoder shows
    st[s0 + SS_TOTAL] = u + st[ox + 2 * m]
    st[s0 + SS_J] = 0.0
    st[s0 + SS_ROUND] += 1.0


@njit(cache=True)
def _round_step(gpar, st):
    """The round's next step (joint rad): the first of the least-norm steps over its
    remaining times, from its first phasors less the steps measured so far."""
    g0 = int(gpar[GP_SP])
    s0 = int(gpar[GP_SP_ST])
    m = int(gpar[g0 + SP_M])
    nc = int(gpar[g0 + SP_NC])
    og = g0 + int(gpar[g0 + SP_OG])
    j = int(st[s0 + SS_J])
    row = og + j * (1 + 2 * nc)
    d = gpar[row] * (st[s0 + SS_TARGET] - st[s0 + SS_TOTAL])
    for i in range(nc):
        d += gpar[row + 1 + 2 * i] * st[s0 + SS_HEAD + i]
        d += gpar[row + 2 + 2 * i] * st[s0 + SS_HEAD + m + i]
    return d


@njit(cache=True)
def _step_done(t, thm, gpar, st):
    """A step has ended: its measured displacement updates its direction's level and the
    round's phasors (the step acts at its slide's middle, 1.5 samples after the pulse)."""
    g0 = int(gpar[GP_SP])
    s0 = int(gpar[GP_SP_ST])
    m = int(gpar[g0 + SP_M])
    nc = int(gpar[g0 + SP_NC])
    ow = g0 + int(gpar[g0 + SP_OW])
    op = g0 + int(gpar[g0 + SP_OP])
    h = gpar[GP_TS]
    J = gpar[g0 + SP_J]
    d = thm - st[s0 + SS_ZSTART]
    dreq = st[s0 + SS_DREQ]
    pulse = st[s0 + SS_PULSE]
    k = SS_LEVP if dreq > 0.0 else SS_LEVN
    if abs(d) > 0.03 * abs(dreq) and d * dreq > 0.0:
        f_obs = pulse * pulse * h * h / (2.0 * J * abs(d) + abs(pulse) * h * h)
        st[s0 + k] = np.sqrt(st[s0 + k] * f_obs)
    delta = d / gpar[g0 + SP_N]
    tau = st[s0 + SS_TP] + 1.5 * h - st[s0 + SS_T0]
    for i in range(nc):
        w = gpar[ow + i]
        st[s0 + SS_HEAD + i] -= delta * gpar[op + i] * np.cos(w * tau)
        st[s0 + SS_HEAD + m + i] -= delta * gpar[op + i] * np.sin(w * tau)
    st[s0 + SS_TOTAL] += delta
    st[s0 + SS_PEND] = 0.0


@njit(cache=True, inline="always")
def _holding_torque(t, gpar, st, s0):
    """The hold: the friction fit's model of the told disturbance class, latched at the
    stop's first pulse."""
    w = gpar[GP_FOMEGA]
    return st[s0 + SS_HA] * np.sin(w * t) + st[s0 + SS_HB] * np.cos(w * t)


@njit(cache=True)
def stop_step(t, z, work, zref, kz, s_f, taumax, gpar, st):
    """One sample of the planned stop on friction (flexarm.control.friction_stop):
    (holding, torque), the torque (the hold and any pulse, without the table's) in use
    where holding.  It arms when the plan comes to rest after a move, observes the chain
    beyond the motor from then on, and steps the stuck motor in rounds that end within
    the settle time; from the first pulse it holds, until the plan moves again."""
    g0 = int(gpar[GP_SP])
    s0 = int(gpar[GP_SP_ST])
    if s_f != 0.0:
        st[s0 + SS_PHASE] = SS_IDLE
        st[s0 + SS_MOVED] = 1.0
        st[s0 + SS_HOLD] = 0.0
        st[s0 + SS_PEND] = 0.0
        return False, 0.0
    im = int(gpar[g0 + SP_MENC])
    thm = z[im]
    N = gpar[g0 + SP_N]
    h = gpar[GP_TS]
    if st[s0 + SS_PHASE] == SS_IDLE:
        if st[s0 + SS_MOVED] == 0.0 or not np.isfinite(thm):
            return False, 0.0
        st[s0 + SS_MOVED] = 0.0
        st[s0 + SS_PHASE] = SS_OBSERVING
        st[s0 + SS_TREST] = t
        st[s0 + SS_J] = gpar[g0 + SP_STEPS]
        st[s0 + SS_NEXT] = t + gpar[g0 + SP_WAIT] * h
        # the hub's rest: the motor encoder's reference at rest, at the joint
        st[s0 + SS_TARGET] = zref[kz, im] / N if kz >= 0 else 0.0
        _chain_start(thm, gpar, st)
        return False, 0.0
    holding = st[s0 + SS_HOLD] != 0.0
    hold = _holding_torque(t, gpar, st, s0) if holding else 0.0
    if not np.isfinite(thm):
        return holding, hold
    spacing = gpar[g0 + SP_SPACING]
    steps = gpar[g0 + SP_STEPS]
    deadline = st[s0 + SS_TREST] + gpar[g0 + SP_SETTLE]
    if t <= deadline + 1e-9:
        # past the settle time no round begins, so the observer's work is done
        _chain_update(thm, work, zref, kz, gpar, st)
    if st[s0 + SS_PEND] != 0.0:
        if thm == st[s0 + SS_ZLAST]:
            st[s0 + SS_STILL] += 1.0
        else:
            st[s0 + SS_STILL] = 0.0
        st[s0 + SS_ZLAST] = thm
        if (st[s0 + SS_STILL] >= gpar[GP_STILL_N]
                or t - st[s0 + SS_TP] >= (spacing - 1.0) * h - 1e-9):
            _step_done(t, thm, gpar, st)
        return holding, hold
    if t < st[s0 + SS_NEXT] - 1e-9:
        return holding, hold
    if st[s0 + SS_J] >= steps:
        # a new round, if it ends within the settle time
        if t + spacing * steps * h > deadline + 1e-9:
            return holding, hold
        _round_start(t, gpar, st)
    if t < st[s0 + SS_T0] + st[s0 + SS_J] * spacing * h - 1e-9:
        return holding, hold
    delta = _round_step(gpar, st)
    st[s0 + SS_J] += 1.0
    if st[s0 + SS_J] >= steps:
        st[s0 + SS_NEXT] = t + gpar[g0 + SP_WAIT] * h
    d = delta * N
    if abs(d) < 1e-6 * N or st[ST_FHAT] <= gpar[GP_FTRUST]:
        # nothing to step, or no friction found: the loop's feedback holds the motor
        return holding, hold
    if not holding:
        # from the first pulse on, the hold is the friction fit's disturbance model
        st[s0 + SS_HOLD] = 1.0
        st[s0 + SS_HA] = st[ST_FTH + 1]
        st[s0 + SS_HB] = st[ST_FTH + 2]
        if st[s0 + SS_LEVP] == 0.0:
            st[s0 + SS_LEVP] = st[ST_FHAT]
            st[s0 + SS_LEVN] = st[ST_FHAT]
        holding = True
        hold = _holding_torque(t, gpar, st, s0)
    F = st[s0 + SS_LEVP] if d > 0.0 else st[s0 + SS_LEVN]
    J = gpar[g0 + SP_J]
    pulse = F / 2.0 + np.sqrt(F * F / 4.0 + 2.0 * J * F * abs(d) / (h * h))
    if d < 0.0:
        pulse = -pulse
    if taumax > 0.0:
        pulse = min(max(pulse, -taumax - hold), taumax - hold)
    st[s0 + SS_PEND] = 1.0
    st[s0 + SS_TP] = t
    st[s0 + SS_DREQ] = d
    st[s0 + SS_PULSE] = pulse
    st[s0 + SS_ZSTART] = thm
    st[s0 + SS_ZLAST] = thm
    st[s0 + SS_STILL] = 0.0
    st[s0 + SS_NPULSE] += 1.0
    return True, hold + pulse
