r"""State estimation for the rig: a Kalman filter on the sampled full plant.

The estimator's model is the exact zero-order-hold (ZOH) sampling of the full linearised
plant at rest (:meth:`flexarm.arm.ArmModel.linearize`: motor, gear, hub and the n beam
modes, the gear mode included), augmented with

* a **disturbance** chain :math:`d_1..d_m` (N m): an unknown torque at the motor (where
  the issue's E(t) enters: the acceleration entry is the motor torque :math:`M_sE/N`),
  modelled as an integrated random walk of order m, :math:`d^{(m)} = w`, white w of
  intensity :math:`S_w` ((N m)^2 / s^(2m-1));
* a white **tip force** of intensity :math:`S_F` (N^2 s), the link's model error (its
  payload, its modes);
* the **measurement filters**: a first-order digital low-pass
  :math:`f_{k+1} = a f_k + (1-a) y_k` on chosen channels is a model state, driven by the
  plant and by the sensor noise.  The estimator then reads the filtered channel and
  assumes white noise of the raw channel's variance after the filter
  (``post_filter_noise``), so that it cannot invert the filter: with a noise-free filter
  model the Kalman filter undoes it exactly and the roll-off is lost.

The state is :math:`\xi = (\delta x, d, f)` with :math:`\delta x = x - x^{ref}` the plant's
deviation from the feedforward's reference state; the nonlinear part of the measurements
is carried by the reference's own measurement (:class:`flexarm.control.lti.Feedforward`).
The process noise is discretised exactly (Van Loan); the measurement-error covariance is
the sensors' own (:meth:`flexarm.arm.SensorSet.covariance`: quantisation
:math:`q^2/12` plus noise).  With filters the process and measurement noises are
correlated; the Riccati equation takes their cross covariance N.

Gains (:class:`KalmanFilter`): the stationary predictor covariance from
``scipy.linalg.solve_discrete_are`` with the cross term, checked against python-control's
``dlqe`` on the equivalent decorrelated problem; the filter gain
:math:`M = PH^T(HPH^T + R)^{-1}` (current estimate) and the predictor gain
:math:`L = (\Phi PH^T + N)(HPH^T + R)^{-1}`.

:func:`check_observable` refuses a sensor set that cannot observe the model (PBH test),
with a one-line :class:`~flexarm.errors.DesignError` naming the set and the mode.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
import scipy.linalg

from ..errors import DesignError

__all__ = ["van_loan", "tip_force_input", "EstimatorModel", "estimator_model",
           "check_observable", "KalmanFilter", "IDEAL_STD"]

#: the ideal full-state "measurement" as the estimator sees it: 1e-8 rad on angles and
#: modal coordinates, 1e-6 per second on rates (three orders below every target; 1e-9
#: made the Riccati equation ill-conditioned)
IDEAL_STD = (1e-8, 1e-6)


def van_loan(A, B, G, S, Ts):
    """(Phi, Gamma, Qd): the ZOH of (A, B) and the exact covariance of the noise G w.

    Van Loan (1978): expm of [[-A, G S G^T], [0, A^T]] Ts gives Qd = F22^T F12.
    """
    n = A.shape[0]
    m = B.shape[1]
    big = np.zeros((n + m, n + m))
    big[:n, :n] = A * Ts
    big[:n, n:] = B * Ts
    E = scipy.linalg.expm(big)
    Phi, Gam = E[:n, :n], E[:n, n:]
    W = G @ np.atleast_2d(S) @ G.T
    vl = np.zeros((2 * n, 2 * n))
    vl[:n, :n] = -A * Ts
    vl[:n, n:] = W * Ts
    vl[n:, n:] = A.T * Ts
    F = scipy.linalg.expm(vl)
    Qd = F[n:, n:].T @ F[:n, n:]
    return Phi, Gam, 0.5 * (Qd + Qd.T)


def tip_force_input(model) -> np.ndarray:
    """Column b of dx/dt = ... + b F: a force F (N) at the tip, normal to the undeflected
    beam, at rest.  Its generalised forces are L on theta_J and phi_i(L) on q_i (the
    virtual work of F on the tip's displacement L dtheta_J + phi(L).dq)."""
    nd = model.n_modes + 2
    M = model.mass_matrix(model.rest_state())
    Qf = np.zeros(nd)
    Qf[1] = model.params.length
    Qf[2:] = model.modes.tip
    b = np.zeros(2 * nd)
    b[nd:] = np.linalg.solve(M, Qf)
    return b


def _sensor_name(sensors) -> str:
    return "the ideal full state" if sensors.ideal else f"sensor set {sensors.name}"


def _sensor_labels(sensors, model) -> list[str]:
    return list(sensors.labels(model) if sensors.ideal else sensors.labels())


@dataclass
class EstimatorModel:
    """The sampled model the estimator (and the regulator) are designed on.

    ``Phi, Gam``: ZOH of the augmented state xi = (dx, d, f), (nxi, nxi) and (nxi, 1);
    ``Qd``: process-noise covariance per sample; ``H``: what the estimator reads, H xi
    (raw channels, or the filter states of filtered ones); ``R``: their error covariance;
    ``N``: the cross covariance E[w v^T] (nonzero with filters); ``C``: the raw channels'
    linearisation on the plant states; ``nx, nd, nf``: the block sizes; ``filt``: each
    channel's filter pole (0 = unfiltered).  ``Q_tip``: the process covariance of a unit
    tip-force intensity (:meth:`with_tip_force`).
    """

    model: object
    sensors: object
    sample_time: float
    Phi: np.ndarray
    Gam: np.ndarray
    Qd: np.ndarray
    H: np.ndarray
    R: np.ndarray
    N: np.ndarray
    C: np.ndarray
    nx: int
    nd: int
    nf: int
    filt: np.ndarray
    Q_tip: np.ndarray = field(repr=False, default=None)
    info: dict = field(default_factory=dict)

    @property
    def size(self) -> int:
        return self.nx + self.nd + self.nf

    @property
    def labels(self) -> list[str]:
        return _sensor_labels(self.sensors, self.model)

    def with_tip_force(self, intensity: float) -> EstimatorModel:
        """The same model with a white tip force of ``intensity`` (N^2 s) added: the
        process covariance is linear in it."""
        Qd = self.Qd + float(intensity) * self.Q_tip
        return replace(self, Qd=0.5 * (Qd + Qd.T),
                       info={**self.info, "S_F": self.info.get("S_F", 0.0) + intensity})

    def state_names(self) -> list[str]:
        names = ["d" + n for n in self.model.layout.names()]
        names += [f"disturbance d_{j + 1}" for j in range(self.nd)]
        labels = self.labels
        names += [f"filter of {labels[i]}" for i in np.nonzero(self.filt > 0)[0]]
        return names


def estimator_model(model, sensors, sample_time: float, dist_order: int = 2,
                    dist_intensity: float = 0.0, filters=None, post_filter_noise: float = 1.0,
                    tip_force_intensity: float = 0.0) -> EstimatorModel:
    """The augmented ZOH model of the module docstring.

    Parameters
    ----------
    model : ArmModel
        The controller's (nominal) model, linearised at rest.
    sensors : SensorSet or Sensor
        The rig's channels, or the ideal full state (then no filters).
    sample_time : float
    dist_order : int
        m: order of the integrated random walk of the motor-torque disturbance (1 random
        walk, 2 integrated random walk, ...); 0 = no disturbance states.
    dist_intensity : float
        S_w, (N m)^2 s^(1-2m).
    filters : dict {channel index: pole a}, optional
        The digital low-pass of those channels, f+ = a f + (1 - a) y.
    post_filter_noise : float
        The white noise assumed after each filter, as a multiple of its raw channel's
        error variance.
    tip_force_intensity : float
        S_F, N^2 s.
    """
    Ts = float(sample_time)
    A, B = model.linearize()
    nx = A.shape[0]
    m = int(dist_order)
    if m < 0:
        raise DesignError(f"estimator.dist_order = {m} is out of range: must be >= 0")
    n = nx + m
    Aa = np.zeros((n, n))
    Aa[:nx, :nx] = A
    Ba = np.zeros((n, 1))
    Ba[:nx] = B
    Ga = np.zeros((n, 1))
    if m:
        Aa[:nx, nx] = B[:, 0]              # d_1 adds to the motor torque
        for j in range(m - 1):
            Aa[nx + j, nx + j + 1] = 1.0   # d_j' = d_(j+1)
        Ga[n - 1, 0] = 1.0                 # d_m' = w
    Phi, Gam, Qd = van_loan(Aa, Ba, Ga, np.array([[float(dist_intensity)]]), Ts)
    bF = np.zeros((n, 1))
    bF[:nx, 0] = tip_force_input(model)
    _, _, QF = van_loan(Aa, Ba, bF, np.array([[1.0]]), Ts)
    if sensors.ideal:
        C = np.eye(nx)
        nd_ = nx // 2
        R0 = np.diag(np.r_[np.full(nd_, IDEAL_STD[0]), np.full(nd_, IDEAL_STD[1])] ** 2)
        filters = None
    else:
        C, D = sensors.linearize(model)
        if np.any(np.abs(D) > 1e-12 * max(np.abs(C).max(), 1.0)):
            # the motor torque reaches the link only through the gear spring: no channel
            # of the rig feeds it through; the model here assumes so
            raise DesignError(f"{_sensor_name(sensors)} has a direct torque feedthrough; "
                              "the estimator assumes none")
        R0 = sensors.covariance()
    p = C.shape[0]
    filt = np.zeros(p)
    for i, a in (filters or {}).items():
        filt[int(i)] = float(a)
    fi = np.nonzero(filt > 0)[0]
    nf = fi.size
    Hx = np.hstack([C, np.zeros((p, m))])
    N_ = n + nf
    Phi_f = np.zeros((N_, N_))
    Phi_f[:n, :n] = Phi
    Gam_f = np.zeros((N_, 1))
    Gam_f[:n] = Gam
    Q_f = np.zeros((N_, N_))
    Q_f[:n, :n] = Qd
    QF_f = np.zeros((N_, N_))
    QF_f[:n, :n] = QF
    Bv = np.zeros((N_, p))                 # how the raw sensor noise enters the states
    for j, i in enumerate(fi):
        a = filt[i]
        Phi_f[n + j, n + j] = a
        Phi_f[n + j, :n] = (1.0 - a) * Hx[i]
        Bv[n + j, i] = 1.0 - a
    H = np.zeros((p, N_))
    Dv = np.eye(p)                         # the raw noise on what the estimator reads
    for i in range(p):
        if filt[i] > 0:
            H[i, n + int(np.nonzero(fi == i)[0][0])] = 1.0
            Dv[i, i] = 0.0
        else:
            H[i, :n] = Hx[i]
    Q_f = Q_f + Bv @ R0 @ Bv.T
    Ncross = Bv @ R0 @ Dv.T
    R = Dv @ R0 @ Dv.T + np.diag(np.where(filt > 0, post_filter_noise * np.diag(R0), 0.0))
    em = EstimatorModel(model, sensors, Ts, Phi_f, Gam_f, 0.5 * (Q_f + Q_f.T), H, R, Ncross,
                        C, nx, m, nf, filt, QF_f,
                        {"S_w": float(dist_intensity), "S_F": 0.0, "dist_order": m,
                         "post_filter_noise": float(post_filter_noise)})
    return em.with_tip_force(tip_force_intensity) if tip_force_intensity else em


def check_observable(em: EstimatorModel, rtol: float = 1e-8) -> None:
    """Refuse a sensor set that cannot observe the estimator's model (PBH test).

    For every eigenvalue lambda of Phi, rank [Phi - lambda I; H] must be full.  Raises a
    one-line :class:`DesignError` naming the set and its first unobservable mode (its
    continuous frequency and the state it lives in most).
    """
    A, T = scipy.linalg.matrix_balance(em.Phi, permute=False)
    t = np.diag(T)
    H = em.H * t[None, :]
    # each channel's row to unit size: the rank test must not depend on units
    H = H / np.maximum(np.abs(H).max(axis=1, keepdims=True), 1e-300)
    n = A.shape[0]
    worst = []
    for lam in np.linalg.eigvals(A):
        _, s, vh = np.linalg.svd(np.vstack([A - lam * np.eye(n), H]))
        if s[-1] <= rtol * max(s[0], 1.0):
            worst.append((lam, int(np.argmax(np.abs(vh[-1].conj() * t)))))
    if worst:
        lam, idx = worst[0]
        s = np.log(complex(lam)) / em.sample_time if abs(lam) > 0 else -np.inf
        raise DesignError(
            f"{_sensor_name(em.sensors)} cannot observe the estimator's model: mode at "
            f"z = {complex(lam):.6g} (|s| = {abs(s):.4g} rad/s), mostly "
            f"{em.state_names()[idx]}; {len(worst)} unobservable eigenvalue(s); add a "
            "sensor that sees it (an encoder for the rigid-body mode)")


@dataclass
class KalmanFilter:
    """Stationary Kalman filter of an :class:`EstimatorModel`.

    ``P``: predicted (a priori) error covariance, the stabilising DARE solution; ``M``:
    filter gain, xi_{k|k} = xi_{k|k-1} + M (z_k - H xi_{k|k-1}); ``L``: predictor gain
    (python-control's ``dlqe`` convention, with the cross term); ``check``: relative
    differences from python-control's solution (with ``verify``).
    """

    em: EstimatorModel
    P: np.ndarray
    M: np.ndarray
    L: np.ndarray
    check: dict

    @classmethod
    def design(cls, em: EstimatorModel, verify: bool = False,
               observable_check: bool = True) -> KalmanFilter:
        if observable_check:
            check_observable(em)
        F, H, Q, R, N = em.Phi, em.H, em.Qd, em.R, em.N
        # scale states and channels for the Riccati solver (entries span 1e-12..1e8)
        _, T = scipy.linalg.matrix_balance(F, permute=False)
        t = np.diag(T).copy()
        sy = np.sqrt(np.diag(R))
        Fs = F * t[None, :] / t[:, None]
        Hs = H * t[None, :] / sy[:, None]
        Qs = Q / np.outer(t, t)
        Rs = R / np.outer(sy, sy)
        Ns = N / np.outer(t, sy)
        # the estimator DARE is the regulator DARE of the dual: (F^T, H^T, Q, R, N)
        try:
            Ps = scipy.linalg.solve_discrete_are(Fs.T, Hs.T, Qs, Rs, s=Ns)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise DesignError(f"the Kalman filter of {_sensor_name(em.sensors)} has no "
                              f"stabilising solution ({exc})") from None
        Ps = 0.5 * (Ps + Ps.T)
        P = Ps * np.outer(t, t)
        S = H @ P @ H.T + R
        M = np.linalg.solve(S.T, (P @ H.T).T).T
        L = np.linalg.solve(S.T, (F @ P @ H.T + N).T).T
        check = {}
        if verify:
            import control

            # control.dlqe takes no cross covariance: the equivalent decorrelated problem
            # F' = F - N R^-1 H, Q' = Q - N R^-1 N^T, whose predictor gain plus N R^-1 is L
            Rinv = np.linalg.inv(Rs)
            Fd = Fs - Ns @ Rinv @ Hs
            Qd = Qs - Ns @ Rinv @ Ns.T
            Lc, Pc, _ = control.dlqe(Fd, np.eye(Fs.shape[0]), Hs, 0.5 * (Qd + Qd.T), Rs)
            Lc = np.asarray(Lc) + Ns @ Rinv
            Ls = L * sy[None, :] / t[:, None]
            check = {"P_rel_diff": float(np.abs(np.asarray(Pc) - Ps).max() / np.abs(Ps).max()),
                     "L_rel_diff": float(np.abs(Lc - Ls).max() / np.abs(Ls).max())}
        return cls(em, P, M, L, check)

    @property
    def poles(self) -> np.ndarray:
        """Eigenvalues of the estimation error's dynamics, Phi - L H."""
        return np.linalg.eigvals(self.em.Phi - self.L @ self.em.H)

    @property
    def cross_gain(self) -> np.ndarray:
        """N S^-1: the part of the prediction due to the cross covariance."""
        S = self.em.H @ self.P @ self.em.H.T + self.em.R
        return self.em.N @ np.linalg.inv(S)
