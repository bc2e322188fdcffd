r"""Fast state feedback on the flexible states (paper section IV.B, eq. 26).

:math:`\tau_f = -K_f x_f` on the deviations of the modal coordinates and of the gear
deflection from their quasi-steady values (:mod:`flexarm.control.perturbation`), with
the gain from a continuous or a discrete (zero-order-hold) LQR, or given.
"""

from __future__ import annotations

import functools

import numpy as np

from ..arm import ArmModel
from ..errors import ConfigError
from .perturbation import SingularPerturbation

__all__ = ["FastFeedback", "fast_lqr", "PAPER_FAST_GAIN"]

PAPER_FAST_GAIN = (-0.7089, -0.418, 6.3735, 0.3369)
"""The paper's K_opt for Q = diag(100, 10, 10, 10), R = 100 (one mode, scaled states)."""


def fast_lqr(A, B, Q, R):
    """``K, S, E = fast_lqr(A, B, Q, R)``: continuous LQR through python-control.

    Minimises the integral of x'Qx + u'Ru for dx/dt = Ax + Bu; u = -Kx.
    """
    import control

    K, S, E = control.lqr(np.asarray(A, float), np.asarray(B, float), np.asarray(Q, float),
                          np.atleast_2d(np.asarray(R, float)))
    return np.asarray(K), np.asarray(S), np.asarray(E)


def _fast_R(R) -> float:
    r = float(np.asarray(R, float).ravel()[0])
    if not (np.isfinite(r) and r > 0):
        raise ConfigError(f"controller.fast.R = {R} is out of range: must be > 0")
    return r


def _expand_weights(Q, n):
    q = np.asarray(Q, float).ravel()
    if q.size == 4:  # per-kind weights of the paper: (q, dq, delta, ddelta), for any n
        q = np.concatenate([np.full(n, q[0]), np.full(n, q[1]), q[2:]])
    if q.size != 2 * n + 2:
        raise ConfigError(f"controller.fast.Q has {q.size} values: give 4 (paper form) or "
                          f"2n+2 = {2 * n + 2}")
    if np.any(q < 0) or not np.all(np.isfinite(q)):
        raise ConfigError("controller.fast.Q must hold finite values >= 0")
    return np.diag(q)


@functools.lru_cache(maxsize=64)
def _dlqr_scaled_gain(params, n_modes, nonlinearity, sample_time, q_diag, R, form):
    """The discrete fast LQR gain on the scaled states (a tuple, for the cache)."""
    import control

    sp = SingularPerturbation(ArmModel(params, n_modes, nonlinearity))
    sp.check_controllable(form)
    A, B = sp.fast_subsystem(form, "physical")
    S = sp.scaling()
    Qp = S[:, None] * np.diag(q_diag) * S[None, :]
    sysd = control.c2d(control.ss(A, B, np.eye(A.shape[0]), 0), sample_time, "zoh")
    Kp, _, _ = control.dlqr(sysd.A, sysd.B, Qp, np.atleast_2d(R))
    return tuple(np.asarray(Kp).ravel() / S)


class FastFeedback:
    """Fast state feedback tau_f = -K_f x_f on the scaled fast states (paper eq. 26, IV.B).

    Build it with :meth:`lqr` (gain computed from the fast subsystem) or :meth:`from_gain`
    (a given gain, e.g. the paper's ``PAPER_FAST_GAIN``).  ``gain_scaled`` acts on
    (k_c(q-q_bar), eps k_c dq, k_c(delta-delta_bar), eps k_c ddelta); ``gain_physical`` on
    the physical deviations.
    """

    def __init__(self, model: ArmModel, gain_scaled, source: str = "given"):
        self.model = model
        self.sp = SingularPerturbation(model)
        n = model.n_modes
        k = np.asarray(gain_scaled, float).ravel()
        if k.size == 4 and n > 1:  # a one-mode gain: leave the higher modes unfed
            k = np.concatenate([[k[0]], np.zeros(n - 1), [k[1]], np.zeros(n - 1), k[2:]])
        if k.size != 2 * n + 2 or not np.all(np.isfinite(k)):
            raise ConfigError(f"controller.fast.gain must have 4 or 2n+2 = {2 * n + 2} "
                              "finite values")
        self.gain_scaled = k
        self.gain_physical = self.sp.physical_gain(k)
        self.source = source

    @classmethod
    def lqr(cls, model, Q=(100.0, 10.0, 10.0, 10.0), R=100.0, form="corrected"):
        sp = SingularPerturbation(model)
        sp.check_controllable(form)
        A, B = sp.fast_subsystem(form, "scaled")
        R = _fast_R(R)
        K, _, _ = fast_lqr(A, B, _expand_weights(Q, model.n_modes), R)
        return cls(model, K, source=f"lqr ({form} fast subsystem)")

    @classmethod
    def dlqr(cls, model, sample_time, Q=(100.0, 10.0, 10.0, 10.0), R=100.0, form="corrected"):
        """Discrete-time LQR on the zero-order-hold equivalent of the fast subsystem.

        The same weights as :meth:`lqr` (on the scaled states), but designed for the
        controller's sample time: at Ts = 1 ms the gear mode (about 5,200 rad/s) lies
        above the Nyquist frequency (3,142 rad/s), so a continuous-time gain applied by
        a sampled controller can destabilise the loop.
        """
        Qs = _expand_weights(Q, model.n_modes)
        R = _fast_R(R)
        # a sweep keeps the controller's nominal model at every point: design it once
        K = _dlqr_scaled_gain(model.params, model.n_modes, model.nonlinearity,
                              float(sample_time), tuple(np.diag(Qs)), R, form)
        return cls(model, np.array(K),
                   source=f"discrete lqr ({form} fast subsystem, Ts = {sample_time:g} s)")

    @classmethod
    def from_gain(cls, model, gain="paper"):
        if isinstance(gain, str):
            if gain != "paper":
                raise ConfigError(f"controller.fast.gain = {gain!r}: the only preset is 'paper'")
            return cls(model, PAPER_FAST_GAIN, source="paper K_opt")
        return cls(model, gain)

    def closed_loop_eigenvalues(self, form="corrected", coordinates="scaled"):
        A, B = self.sp.fast_subsystem(form, coordinates)
        k = self.gain_scaled if coordinates == "scaled" else self.gain_physical
        return np.linalg.eigvals(A - B @ k[None, :])

    def settings(self):
        return {"source": self.source, "gain_scaled": self.gain_scaled.tolist()}
