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
    at c lasting d; table: linear interpolation of rtab columns (t, r, dr, ddr).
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


@njit(cache=True)
def block_step(t, k, z, y, r, dr, ddr, cp, cs, kf, aq, tab, grid, rules, centres, half_width,
               Ac, Bc, Bw, Cc, Dc, xc, tff, zref, xref, taumax, work):
    """One sample of the block controller: feedforward + linear block + nonlinear law.

    ``tau = sat(tau_ff[k] + v_0 + law(y_law))``, where the linear block (any discrete LTI
    system, state ``xc``) reads the measurement's deviation from the reference,
    ``e = z - zref[k]``, and the torque it commanded last, ``w = tau - tau_ff[k]`` (for
    an observer that must know the saturated torque):

        v = Cc xc + Dc e,        xc <- Ac xc + Bc e + Bw w .

    Row 0 of v is a torque (N m); further rows, if any, are a state estimate's deviation
    from the reference state, and the law then reads ``y_law = xref[k] + v[1:]``; without
    them it reads ``y``, the measured state (ideal measurement).  The law is
    :func:`control_step` (code ``SLOW_NONE`` for none).  Tables hold their last row past
    their end; an empty ``tff`` is zero feedforward.  ``taumax`` > 0 limits the total.
    ``work``: scratch of at least ``len(e) + len(v) + len(xc) + len(y)``.
    """
    nz = z.shape[0]
    m = xc.shape[0]
    nv = Cc.shape[0]
    ns = y.shape[0]
    o_v = nz
    o_x = nz + nv
    o_y = o_x + m
    kk = k
    if kk > tff.shape[0] - 1:
        kk = tff.shape[0] - 1
    tau_ff = tff[kk] if kk >= 0 else 0.0
    kz = k
    if kz > zref.shape[0] - 1:
        kz = zref.shape[0] - 1
    for i in range(nz):
        work[i] = z[i] - (zref[kz, i] if kz >= 0 else 0.0)
    for i in range(nv):
        v = 0.0
        for j in range(m):
            v += Cc[i, j] * xc[j]
        for j in range(nz):
            v += Dc[i, j] * work[j]
        work[o_v + i] = v
    tau = tau_ff
    if nv > 0:
        tau += work[o_v]
    if nv > 1:
        kx = k
        if kx > xref.shape[0] - 1:
            kx = xref.shape[0] - 1
        for i in range(ns):
            work[o_y + i] = (xref[kx, i] if kx >= 0 else 0.0) + work[o_v + 1 + i]
        tau += control_step(t, work[o_y:o_y + ns], r, dr, ddr, cp, cs, kf, aq, tab, grid,
                            rules, centres, half_width)
    else:
        tau += control_step(t, y, r, dr, ddr, cp, cs, kf, aq, tab, grid, rules, centres,
                            half_width)
    tau = _sat(tau, taumax)
    w = tau - tau_ff
    for i in range(m):
        a = Bw[i] * w
        for j in range(m):
            a += Ac[i, j] * xc[j]
        for j in range(nz):
            a += Bc[i, j] * work[j]
        work[o_x + i] = a
    for i in range(m):
        xc[i] = work[o_x + i]
    return tau
