r"""Singular-perturbation split of the arm into a slow (rigid) and a fast (flexible) part.

Paper section III and ``docs/paper-notes.md`` (the fast subsystem's rows).  With
:math:`k_c = \min(K, \omega_i^2)`,
:math:`\mu = 1/k_c`, :math:`\varepsilon = \sqrt\mu`, the link block of the mass matrix at
q = 0, :math:`M_0 = [[I_0, h^T], [h, I]]`, and :math:`H = M_0^{-1}`:

* slow model (eq. 22): :math:`\ddot{\bar\theta} = N\bar\tau/(I_0 + N^2 J_M)`;
* quasi-steady deflections (eqs. 15-16): :math:`\bar\delta = (N\bar\tau - N^2 J_M
  \ddot{\bar\theta})/K` and :math:`\bar q = \Omega^{-2} H_{22}^{-1} H_{21}(N\bar\tau -
  N^2 J_M\ddot{\bar\theta}) = -\Omega^{-2} h\,\ddot{\bar\theta}`;
* fast subsystem, state :math:`x_f = (k_c(q-\bar q),\ \varepsilon k_c\dot q,\
  k_c(\delta-\bar\delta),\ \varepsilon k_c\dot\delta)` in fast time :math:`t/\varepsilon`.

The **corrected** fast model is the linearisation of the full plant (tested against a
finite-difference Jacobian); its deflection row is

.. math::

    \eta_{\delta}'' = H_{12}\tilde K_w\eta_q - (H_{11} + 1/(N^2 J_M))\tilde K\eta_\delta
                     + \tau_f/(N J_M).

The paper's **literal** eq. 24 keeps only :math:`-\tilde K\eta_\delta/(N^2 J_M)` in that
row; it is available as ``form="paper"`` for comparison.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ..arm import ArmModel
from ..errors import DesignError

__all__ = ["SingularPerturbation", "FAST_FORMS", "controllable"]

FAST_FORMS = ("corrected", "paper")


def controllable(A, B, rtol: float = 1e-9) -> bool:
    """PBH test: rank [A - lambda I, B] = n at every eigenvalue of A.

    A is balanced first (a diagonal similarity, ``scipy.linalg.matrix_balance``): the
    scaled fast subsystem has entries up to 7e6 at n = 12 while its eigenvalues stay below
    1e3, and the unbalanced test called it uncontrollable (smallest relative singular
    value 2e-10; balanced it is 4e-4).
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float).reshape(A.shape[0], -1)
    n = A.shape[0]
    A, T = scipy.linalg.matrix_balance(A, permute=False)
    B = B / T[np.arange(n), np.arange(n)][:, None]
    for lam in np.linalg.eigvals(A):
        m = np.hstack([A - lam * np.eye(n), B])
        sv = np.linalg.svd(m, compute_uv=False)
        if sv[-1] <= rtol * max(sv[0], 1.0):
            return False
    return True


@dataclass(frozen=True)
class SingularPerturbation:
    """Two-time-scale split of an :class:`ArmModel` about q = 0 (paper eqs. 8-24)."""

    model: ArmModel

    # --- scales ---------------------------------------------------------------------
    @property
    def k_c(self) -> float:
        """Common stiffness scale k_c = min(K, k_1..k_n), k_i = omega_i^2."""
        return float(min(self.model.params.gear_stiffness, self.model.omega2.min()))

    @property
    def mu(self) -> float:
        return 1.0 / self.k_c

    @property
    def epsilon(self) -> float:
        return float(np.sqrt(self.mu))

    @property
    def H(self) -> np.ndarray:
        """Inverse of the link block of the mass matrix at q = 0 (eq. 8)."""
        m = self.model
        n = m.n_modes
        M0 = np.eye(n + 1)
        M0[0, 0] = m.I0
        M0[0, 1:] = M0[1:, 0] = m.h
        return np.linalg.inv(M0)

    # --- slow part --------------------------------------------------------------------
    @property
    def slow_inertia(self) -> float:
        """M_11(q=0) + N^2 J_M = I_0 + N^2 J_M."""
        return self.model.slow_inertia

    def slow_acceleration(self, tau_bar):
        """Eq. 22: the rigid arm's joint acceleration for motor torque tau_bar."""
        return self.model.params.gear_ratio * np.asarray(tau_bar) / self.slow_inertia

    def slow_matrices(self):
        """(A, B) of the slow model with state (theta_J, dtheta_J)."""
        A = np.array([[0.0, 1.0], [0.0, 0.0]])
        B = np.array([[0.0], [self.model.params.gear_ratio / self.slow_inertia]])
        return A, B

    def quasi_steady(self, tau_bar, ddtheta_bar=None):
        """(q_bar, delta_bar): deflections the fast states settle to (eqs. 15-16).

        ``ddtheta_bar`` defaults to the slow-model acceleration of ``tau_bar``.
        """
        p = self.model.params
        tau_bar = float(tau_bar)
        acc = self.slow_acceleration(tau_bar) if ddtheta_bar is None else float(ddtheta_bar)
        joint_torque = p.gear_ratio * tau_bar - p.gear_ratio**2 * p.motor_inertia * acc
        delta_bar = joint_torque / p.gear_stiffness
        H = self.H
        q_bar = (np.linalg.solve(H[1:, 1:], H[1:, 0]) * joint_torque) / self.model.omega2
        return q_bar, delta_bar

    @property
    def quasi_steady_coefficients(self) -> np.ndarray:
        """a with q_bar = a * ddtheta_bar, a = -h / omega^2 (for the controller kernels)."""
        return -self.model.h / self.model.omega2

    # --- fast part --------------------------------------------------------------------
    def scaling(self) -> np.ndarray:
        """Diagonal S with x_f = S x_phys, x_phys = (q - q_bar, dq, delta - delta_bar, ddelta)."""
        n = self.model.n_modes
        kc, eps = self.k_c, self.epsilon
        return np.concatenate([np.full(n, kc), np.full(n, eps * kc), [kc, eps * kc]])

    def fast_subsystem(self, form: str = "corrected", coordinates: str = "scaled"):
        """(A_f, B_f) of the fast subsystem, (2n+2) states, one input tau_f.

        Parameters
        ----------
        form : {"corrected", "paper"}
            The linearisation of the full plant, or the paper's literal eq. 24.
        coordinates : {"scaled", "physical"}
            Scaled states in fast time t_f = t / epsilon (as the paper), or the physical
            states (q - q_bar, dq, delta - delta_bar, ddelta) in seconds.
        """
        if form not in FAST_FORMS:
            raise DesignError(f"fast.form = {form!r} is not allowed; choose corrected or paper")
        if coordinates not in ("scaled", "physical"):
            raise DesignError(f"fast.coordinates = {coordinates!r} is not allowed; "
                              "choose scaled or physical")
        m = self.model
        p = m.params
        n = m.n_modes
        H = self.H
        H11, H12, H21, H22 = H[0, 0], H[0, 1:], H[1:, 0], H[1:, 1:]
        K, N, JM = p.gear_stiffness, p.gear_ratio, p.motor_inertia
        W2 = np.diag(m.omega2)
        A = np.zeros((2 * n + 2, 2 * n + 2))
        A[:n, n:2 * n] = np.eye(n)
        A[2 * n, 2 * n + 1] = 1.0
        A[n:2 * n, :n] = -H22 @ W2
        A[n:2 * n, 2 * n] = H21 * K
        if form == "corrected":
            A[2 * n + 1, :n] = H12 @ W2
            A[2 * n + 1, 2 * n] = -(H11 + 1.0 / (N**2 * JM)) * K
            # damping (zero in Table I): modal 2 zeta omega, gear c_J, motor c_M
            Cm = np.diag(m.modal_c)
            cj, cm = p.joint_damping, p.motor_damping
            A[n:2 * n, n:2 * n] = -H22 @ Cm
            A[n:2 * n, 2 * n + 1] = H21 * cj
            A[2 * n + 1, n:2 * n] = H12 @ Cm
            A[2 * n + 1, 2 * n + 1] = -(H11 + 1.0 / (N**2 * JM)) * cj - cm / JM
        else:
            A[2 * n + 1, 2 * n] = -K / (N**2 * JM)
        B = np.zeros((2 * n + 2, 1))
        B[2 * n + 1, 0] = 1.0 / (N * JM)
        if coordinates == "physical":
            return A, B
        S = self.scaling()
        eps = self.epsilon
        return eps * (S[:, None] * A / S[None, :]), eps * S[:, None] * B

    def physical_gain(self, K_scaled) -> np.ndarray:
        """Gain on physical fast states from a gain on the scaled ones: K_phys = K_f S."""
        return np.asarray(K_scaled, float).ravel() * self.scaling()

    def check_controllable(self, form: str = "corrected") -> None:
        A, B = self.fast_subsystem(form, "scaled")
        if not controllable(A, B):
            raise DesignError(f"the {form} fast subsystem (A_f, B_f) is not controllable: "
                              "a fast state feedback cannot be designed for this arm")
