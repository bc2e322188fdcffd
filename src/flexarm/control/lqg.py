r"""Feedback for the rig: a discrete LQR on the whole sampled plant, with the Kalman
filter of :mod:`flexarm.control.estimation`, as one :class:`LinearController`.

Everything is in deviations from the feedforward's reference:
:math:`\delta x = x - x^{ref}_k`, :math:`\delta u = u - \tau^{ff}_k`,
:math:`e = z - z^{ref}_k`.

.. math::

    \delta u_k = -K_x\hat{\delta x} - \bar d - K_z\zeta_k ,\qquad
    \bar d = \hat d_1 + \hat d_2 T_s/2 + \hat d_3 T_s^2/6 + \dots

* :math:`\hat{\delta x}, \hat d`: the current estimate :math:`\hat\xi_{k|k}`, or the
  one-step prediction :math:`\hat\xi_{k+1|k}` with a one-sample computation delay (the
  optimal LQG for a pure input delay);
* :math:`\bar d`: the estimated motor-torque disturbance is **cancelled**, not weighted
  (it enters where the torque does and is not controllable): the mean of its estimated
  polynomial motion over the hold;
* :math:`\zeta = (\zeta_i, r_1, r_1', \dots)`: the integral of the **measured** hub error
  (the joint encoder's deviation; the estimate when there is no joint encoder) and
  optional discrete resonators at the reference's harmonics (an internal model), driven
  by the same error, so that an estimator biased by model error cannot bias the hub;
* :math:`K = (K_x, K_\zeta)`: one discrete LQR (python-control ``dlqr``, checked against
  scipy's DARE) on the ZOH plant augmented with :math:`\zeta`.

**Wind-up.** The compiled block is linear.  The observer is told the torque actually
commanded, after the limit (the block's input :math:`B_w`), so its estimate stays
consistent with the plant under saturation.  The integral and resonator states use
*back-calculation*: they are moved, along :math:`K_\zeta^T`, by the least change that
removes a fraction :math:`g = 1 - e^{-\omega_\zeta T_s}` of the torque the limit cut off
per sample, :math:`\zeta^+ = F_\zeta\zeta + b_\zeta e - g\,K_\zeta^T(\delta u_{sat} -
\delta u)/|K_\zeta|^2`: with :math:`\omega_\zeta` the integral weight's own frequency the
unwinding is as fast as the integral loop it protects.  Unsaturated, the term is zero
and the controller is the LQG exactly.  (On the rig's tasks the torque peaks at 0.26 of
1.91 N m; the term matters only for gross errors, which ``tests/test_rig.py`` makes.)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from ..errors import DesignError
from . import kernel as ck
from .estimation import KalmanFilter
from .lti import LinearController

__all__ = ["RegulatorRules", "Regulator", "design_regulator", "energy_weight",
           "resonator_block", "realization", "RigController", "min_damping", "grid_max"]


def resonator_block(omegas, Ts, integral=True):
    """Discrete internal model: zeta = (integral, r_1, r_1', ...), zeta+ = F zeta + b e.

    The integral is zeta_i+ = zeta_i + Ts e; a resonator at omega is the exact rotation
    by omega Ts, driven by Ts e on its second state."""
    nz = (1 if integral else 0) + 2 * len(omegas)
    F = np.zeros((nz, nz))
    b = np.zeros(nz)
    i0 = 0
    if integral:
        F[0, 0] = 1.0
        b[0] = Ts
        i0 = 1
    for j, w in enumerate(omegas):
        c, s = np.cos(w * Ts), np.sin(w * Ts)
        i = i0 + 2 * j
        F[i:i + 2, i:i + 2] = [[c, s], [-s, c]]
        b[i + 1] = Ts
    return F, b


def energy_weight(model) -> np.ndarray:
    """The quadratic form of the mechanical energy T + V at rest (state layout of
    ArmModel): 1/2 K on the positions, 1/2 M on the rates."""
    nd = model.n_modes + 2
    M = model.mass_matrix(model.rest_state())
    W = np.zeros((2 * nd, 2 * nd))
    W[:nd, :nd] = 0.5 * model.stiffness_matrix()
    W[nd:, nd:] = 0.5 * M
    return W


def grid_max(f, grid, iters: int = 40):
    """Maximise f over a 1-D grid: the best grid point, then a golden section between its
    neighbours.  Returns (x, f(x), [f on the grid]); the rules' scalar optima (the torque
    weight here, the servo's bandwidth in :mod:`flexarm.control.rig`) are found so."""
    vals = [f(x) for x in grid]
    i = int(np.argmax(vals))
    a, b = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    g = (np.sqrt(5) - 1) / 2
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = f(c), f(d)
    for _ in range(iters):
        if fc > fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = f(d)
    x = 0.5 * (a + b)
    return x, f(x), vals


def min_damping(z, band, Ts, oscillatory_only=False) -> float:
    """The least damping ratio of the continuous equivalents of the z-poles below
    ``band`` rad/s (1.0 if there are none)."""
    s = np.log(np.asarray(z, complex)) / Ts
    sel = np.abs(s) < band
    if oscillatory_only:
        sel &= np.abs(s.imag) > 1e-9
    s = s[sel]
    return float(np.min(-s.real / np.abs(s))) if s.size else 1.0


@dataclass(frozen=True)
class RegulatorRules:
    """The regulator's settings; None means: derive it from its rule (module docs).

    ``omega_ref``: the reference's fundamental (rad/s) for the internal model, None for
    none; ``harmonics``: an explicit list of resonator frequencies instead of the rule
    (k omega_ref <= omega_1 / separation); ``r``: the torque weight (None: the
    max-min-damping rule).
    """

    omega_c: float | None = None
    separation: float = 2.0
    integral: bool = True
    omega_ref: float | None = None
    harmonics: tuple | None = None
    r: float | None = None


@dataclass
class Regulator:
    """The LQR gains and how they were derived."""

    Kx: np.ndarray
    Kz: np.ndarray
    Fz: np.ndarray
    bz: np.ndarray
    omegas: tuple
    r: float
    omega_c: float
    omega_z: float
    band: float
    poles: np.ndarray
    check: dict = field(default_factory=dict)


def _dlqr_scipy(F, G, Q, r):
    P = scipy.linalg.solve_discrete_are(F, G, Q, np.array([[r]]))
    K = np.linalg.solve(np.array([[r]]) + G.T @ P @ G, G.T @ P @ F)
    return K, np.linalg.eigvals(F - G @ K)


def design_regulator(em, rules: RegulatorRules = RegulatorRules()) -> Regulator:
    """Discrete LQR on (dx, zeta) of the estimator model's plant block, by the rules:

    * state weight: the deviation's mechanical energy (M, K at rest), plus a virtual hub
      spring 1/2 k_c e^2 with k_c = M_s omega_c^2 (omega_c = omega_1, the first chain
      frequency with the motor locked: a hub loop cannot usefully be stiffer than the
      beam it moves), plus 1/2 k_c omega_z^2 |zeta|^2, omega_z = omega_1 / separation;
      times Ts (energy x time per sample);
    * internal model: resonators at k omega_ref <= omega_z;
    * torque weight r: the value that maximises the least damping ratio of the closed-loop
      poles below sqrt(omega_1 omega_2) (the hub, first-mode and internal-model group);
      where that optimum is flat (within 1 %), the largest such r (the gentlest loop).
    """
    import control

    model = em.model
    Ts = em.sample_time
    nx = em.nx
    Phi, Gam = em.Phi[:nx, :nx], em.Gam[:nx]
    wl = model.chain_frequencies(motor_locked=True)
    w1 = float(wl[0])
    w2 = float(wl[1]) if wl.size > 1 else 10.0 * w1
    wc = w1 if rules.omega_c is None else float(rules.omega_c)
    if not rules.separation > 1.0:
        raise DesignError(f"controller.rig.separation = {rules.separation} is out of range: "
                          "must be > 1")
    wz = w1 / rules.separation
    if rules.harmonics is not None:
        omegas = tuple(float(w) for w in rules.harmonics)
    elif rules.omega_ref:
        kmax = int(np.floor(wz / rules.omega_ref + 1e-9))
        omegas = tuple(k * float(rules.omega_ref) for k in range(1, kmax + 1))
    else:
        omegas = ()
    Fz, bz = resonator_block(omegas, Ts, rules.integral)
    nz = Fz.shape[0]
    na = nx + nz
    F = np.zeros((na, na))
    G = np.zeros((na, 1))
    F[:nx, :nx] = Phi
    G[:nx] = Gam
    F[nx:, nx:] = Fz
    F[nx:, 1] = bz                      # driven by the hub error e = dtheta_J
    kc = model.slow_inertia * wc**2
    Q = np.zeros((na, na))
    Q[:nx, :nx] = energy_weight(model)
    Q[1, 1] += 0.5 * kc
    Q[nx:, nx:] = 0.5 * kc * wz**2 * np.eye(nz)
    Q *= Ts
    band = float(np.sqrt(w1 * w2))

    def zeta(r):
        return min_damping(_dlqr_scipy(F, G, Q, r)[1], band, Ts)

    if rules.r is None:
        # the search in units of the weight at which one sample's torque costs the kinetic
        # energy it gives the slow inertia, r_ref = N^2 Ts^2 / M_s (0.0415 for Table I)
        r_ref = model.params.gear_ratio**2 * Ts**2 / model.slow_inertia
        grid = r_ref * np.logspace(-4.0, 3.0, 57)
        log_r, best, vals = grid_max(lambda x: zeta(np.exp(x)), np.log(grid))
        r = float(np.exp(log_r))
        flat = [g_ for g_, v in zip(grid, vals, strict=True) if v >= 0.99 * best]
        if flat and max(flat) > r:
            r = float(max(flat))
    else:
        r = float(rules.r)
        if not (np.isfinite(r) and r > 0):
            raise DesignError(f"controller.rig.r = {r} is out of range: must be > 0")
    K, _, E = control.dlqr(F, G, Q, np.array([[r]]))
    K, E = np.asarray(K), np.asarray(E)
    Ks, _ = _dlqr_scipy(F, G, Q, r)
    check = {"K_rel_diff_scipy": float(np.abs(Ks - K).max() / np.abs(K).max()),
             "min_damping": min_damping(E, band, Ts)}
    return Regulator(K[0, :nx].copy(), K[0, nx:].copy(), Fz, bz, omegas, r, wc, wz, band, E,
                     check)


def realization(kf: KalmanFilter, reg: Regulator | None, hub_channel: int | None,
                delay: int = 0, cancel_disturbance: bool = True, estimate_rows: bool = False,
                anti_windup: float | None = None):
    """(A, B, Bw, C, D) of the controller as a :class:`LinearController` block.

    Block state c = (xi prior [nxi], zeta [nz], f [nf][, the deviation torque held over
    the current sample, with ``delay``]); input e = z - z_ref (all channels) and
    w = u_sat - tau_ff (the torque commanded, after the limit).  Row 0 of the output is
    the torque deviation; with ``estimate_rows`` rows 1..ns are the state estimate's
    deviation from x_ref (the current estimate, for a law on estimated states).
    ``reg`` None: no linear torque (a law does the feedback).  ``anti_windup``: the
    back-calculation fraction g per sample (module docstring); None or 0 for none.
    """
    em = kf.em
    nxi, p = em.size, em.H.shape[0]
    nx, nd, nf = em.nx, em.nd, em.nf
    fidx = np.nonzero(em.filt > 0)[0]
    a = em.filt[fidx]
    if reg is None:
        Kx, Kz, Fz, bz = np.zeros(nx), np.zeros(0), np.zeros((0, 0)), np.zeros(0)
    else:
        Kx, Kz, Fz, bz = reg.Kx, reg.Kz, reg.Fz, reg.bz
    nz = Fz.shape[0]
    Kd = np.array([em.sample_time**j / float(np.prod(np.arange(1, j + 2))) for j in range(nd)])
    if not cancel_disturbance:
        Kd = np.zeros(nd)
    Kxi = np.concatenate([Kx, Kd, np.zeros(nf)])
    # what the estimator reads: zm = Sy e + Sf f (filtered channels read their filter)
    Sy = np.eye(p)
    Sy[fidx, fidx] = 0.0
    Sf = np.zeros((p, nf))
    Sf[fidx, np.arange(nf)] = 1.0
    M, H, Phi, Gam, Nk = kf.M, em.H, em.Phi, em.Gam[:, 0], kf.cross_gain
    I = np.eye(nxi)
    # post = post_xi xi + post_f f + post_y e ;  nu = -H xi + Sf f + Sy e
    post_xi, post_f, post_y = I - M @ H, M @ Sf, M @ Sy
    nu_xi, nu_f, nu_y = -H, Sf, Sy
    if hub_channel is not None:
        e_xi, e_f, e_y = np.zeros(nxi), np.zeros(nf), np.eye(p)[hub_channel]
    else:   # the hub error from the estimate
        e_xi, e_f, e_y = post_xi[1], post_f[1], post_y[1]
    nh = 1 if delay else 0
    nc = nxi + nz + nf + nh
    ix, iz, i_f = slice(0, nxi), slice(nxi, nxi + nz), slice(nxi + nz, nxi + nz + nf)
    ns = nx
    nv = 1 + (ns if estimate_rows else 0)
    A = np.zeros((nc, nc))
    B = np.zeros((nc, p))
    Bw = np.zeros(nc)
    C = np.zeros((nv, nc))
    D = np.zeros((nv, p))
    # the prediction xi+ = Phi post + Gam held + Nk nu
    pred_xi = Phi @ post_xi + Nk @ nu_xi
    pred_f = Phi @ post_f + Nk @ nu_f
    pred_y = Phi @ post_y + Nk @ nu_y
    A[ix, ix] = pred_xi
    A[ix, i_f] = pred_f
    B[ix] = pred_y
    if delay == 0:
        Bw[ix] = Gam                     # held over [t_k, t_k+1): the torque computed now
        # du = -Kxi post - Kz zeta
        C[0, ix] = -Kxi @ post_xi
        C[0, iz] = -Kz
        C[0, i_f] = -Kxi @ post_f
        D[0] = -Kxi @ post_y
    else:
        A[ix, -1] = Gam                  # held over [t_k, t_k+1): the torque computed last
        # du = -Kxi xi_pred - Kz zeta_pred, zeta_pred = Fz zeta + bz e
        C[0, ix] = -Kxi @ pred_xi - Kz @ np.outer(bz, e_xi)
        C[0, iz] = -Kz @ Fz
        C[0, i_f] = -Kxi @ pred_f - Kz @ np.outer(bz, e_f)
        C[0, -1] = -Kxi @ Gam
        D[0] = -Kxi @ pred_y - Kz @ np.outer(bz, e_y)
        Bw[-1] = 1.0                     # the torque computed now is held next
    # zeta+ = Fz zeta + bz e
    A[iz, iz] = Fz
    A[iz, ix] += np.outer(bz, e_xi)
    A[iz, i_f] += np.outer(bz, e_f)
    B[iz] += np.outer(bz, e_y)
    if anti_windup and nz and np.any(Kz):
        # zeta+ -= g Kz^T (w - du) / |Kz|^2, du = C[0] c + D[0] e
        kdir = anti_windup * Kz / float(Kz @ Kz)
        A[iz] += np.outer(kdir, C[0])
        B[iz] += np.outer(kdir, D[0])
        Bw[iz] -= kdir
    # f+ = a f + (1 - a) e
    if nf:
        A[i_f, i_f] = np.diag(a)
        B[i_f, fidx] = np.diag(1.0 - a)
    if estimate_rows:
        C[1:, ix] = post_xi[:ns]
        C[1:, i_f] = post_f[:ns]
        D[1:] = post_y[:ns]
    return A, B, Bw, C, D


class RigController(LinearController):
    """A :class:`LinearController` that keeps its design: the Kalman filter, the
    regulator, the rules' derived settings (``info``) and the block layout, so that the
    state estimate can be read back (:meth:`state_estimate`)."""

    def __init__(self, model, blocks, sample_time, measurement, feedforward, torque_limit,
                 reference, law=None, kf=None, reg=None, info=None, name="rig",
                 x_reference=None):
        A, B, Bw, C, D = blocks
        super().__init__(model, A, B, C, D, sample_time, measurement, Bw=Bw,
                         feedforward=feedforward, torque_limit=torque_limit, law=law,
                         name=name, reference=reference)
        self.kf = kf
        self.reg = reg
        self.info = {} if info is None else info
        #: the reference state the estimate deviates from (the block's x table unless a
        #: law reads another)
        self.x_reference = self._xref if x_reference is None else x_reference

    def state_estimate(self, k: int) -> np.ndarray:
        """x_ref[k] + the block's predicted deviation: after the step of sample k - 1
        (or a run of k samples), the estimate of the state at t_k."""
        if self.kf is None:
            raise ValueError(f"controller {self.name!r} has no state estimator: its block "
                             "state is not an estimate")
        nx = self.model.layout.size
        row = ck.table_row(k, self.x_reference.shape[0], int(self._gpar[ck.GP_PERIOD]))
        return self.x_reference[row] + self._xc[:nx]

    def settings(self) -> dict:
        d = super().settings()
        d["design"] = {k: v for k, v in self.info.items() if not k.startswith("_")}
        return d
