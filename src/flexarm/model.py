r"""Equations of motion of the flexible-joint / flexible-link arm.

Coordinates :math:`(\theta_M, \theta_J, q_1..q_n)`, with the harmonic-drive deflection
:math:`\delta = \theta_M/N - \theta_J`.  With mass-normalised clamped-mass modes the
energies (paper eqs. 4-5, ``NOTES.md`` section 3) are

.. math::

    T = \tfrac12 J_M\dot\theta_M^2
      + \tfrac12 (I_0 + q^T C q)\dot\theta_J^2 + \dot\theta_J\, h^T\dot q
      + \tfrac12 \dot q^T\dot q, \qquad
    V = \tfrac12 K\delta^2 + \tfrac12 q^T\Omega^2 q,

where :math:`C` depends on the ``nonlinearity`` option:

* ``"paper"``: :math:`C = M_u = \int\rho A\phi\phi^T dx + m_p\phi(L)\phi(L)^T`, the
  classical model of eq. 6 (centrifugal softening only; the default);
* ``"stiffened"``: :math:`C = M_u - G`, adding the foreshortening of the beam,
  :math:`u_x = -\tfrac12\int_0^x u'^2`, to the kinetic energy (geometric stiffening,
  Kane, Ryan & Banerjee 1987).  This second-order form is valid only while
  :math:`q^T(G - M_u)q` stays well below the hub's residual inertia :math:`I_0 - h^Th`
  (about 3e-4 kg m^2, a tip deflection of roughly 7 cm, for Table I with two modes): beyond
  that the link block of the mass matrix stops being positive definite;
* ``"linear"``: :math:`C = 0`, the small-motion model.

Lagrange's equations give

.. math::

    J_M\ddot\theta_M = \tau_M - \frac{K\delta + c_J\dot\delta}{N} - c_M\dot\theta_M

    (I_0 + q^TCq)\ddot\theta_J + h^T\ddot q + 2\dot\theta_J\, q^TC\dot q
        = K\delta + c_J\dot\delta + \tau_J

    h\ddot\theta_J + \ddot q - \dot\theta_J^2 C q + 2Z\Omega\dot q + \Omega^2 q = 0 .

The link block of the mass matrix, ``[[m11, h^T], [h, I]]``, is solved in O(n) through its
Schur complement ``m11 - h^T h`` (positive: the hub inertia the n modes do not carry).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.linalg

from .errors import ConfigError
from .modes import ModeSet, clamped_mass_modes
from .parameters import TABLE_I, ArmParameters

__all__ = ["ArmModel", "NONLINEARITIES", "StateLayout"]

NONLINEARITIES = ("paper", "stiffened", "linear")


@dataclass(frozen=True)
class StateLayout:
    """Index map of the state vector x = [theta_M, theta_J, q_1..q_n, and their rates]."""

    n_modes: int

    @property
    def n_dof(self) -> int:
        return self.n_modes + 2

    @property
    def size(self) -> int:
        return 2 * self.n_dof

    theta_M = 0
    theta_J = 1

    @property
    def q(self) -> slice:
        return slice(2, 2 + self.n_modes)

    @property
    def dtheta_M(self) -> int:
        return self.n_dof

    @property
    def dtheta_J(self) -> int:
        return self.n_dof + 1

    @property
    def dq(self) -> slice:
        return slice(self.n_dof + 2, 2 * self.n_dof)

    def names(self) -> list[str]:
        n = self.n_modes
        return (["theta_M", "theta_J"] + [f"q_{i + 1}" for i in range(n)]
                + ["dtheta_M", "dtheta_J"] + [f"dq_{i + 1}" for i in range(n)])


class ArmModel:
    """The full nonlinear n-mode plant of the paper's arm.

    Parameters
    ----------
    params : ArmParameters
        Physical parameters (default Table I, density corrected).
    n_modes : int
        Number of assumed clamped-mass modes (1 to 40).
    nonlinearity : {"paper", "stiffened", "linear"}
        Which kinetic-energy model to use; see the module docstring.

    Notes
    -----
    State vector ``x = [theta_M, theta_J, q_1..q_n, dtheta_M, dtheta_J, dq_1..dq_n]``.
    Inputs are the motor torque ``tau_M`` (N m, motor side) and an optional external
    torque on the joint ``tau_J`` (N m).
    """

    def __init__(self, params: ArmParameters = TABLE_I, n_modes: int = 2,
                 nonlinearity: str = "paper"):
        if nonlinearity not in NONLINEARITIES:
            raise ConfigError(f"model.nonlinearity = {nonlinearity!r} is not allowed; "
                              f"choose one of {', '.join(NONLINEARITIES)}")
        self.params = params
        self.modes: ModeSet = clamped_mass_modes(params, n_modes)
        self.nonlinearity = nonlinearity
        self.layout = StateLayout(self.modes.n)
        p = params
        self.zeta = np.array(p.damping_ratios(self.modes.n))
        self.I0 = p.hub_inertia_rigid
        self.h = self.modes.coupling.copy()
        self.omega = self.modes.omega.copy()
        self.omega2 = self.omega**2
        if nonlinearity == "paper":
            self.C = self.modes.displacement_gram.copy()
        elif nonlinearity == "stiffened":
            self.C = self.modes.displacement_gram - self.modes.geometric_stiffness
        else:
            self.C = np.zeros((self.modes.n, self.modes.n))
        self.modal_c = 2.0 * self.zeta * self.omega

    def __repr__(self):
        return (f"ArmModel(n_modes={self.n_modes}, nonlinearity={self.nonlinearity!r}, "
                f"tip_mass={self.params.tip_mass:g})")

    @property
    def n_modes(self) -> int:
        return self.modes.n

    def with_params(self, **changes) -> ArmModel:
        """The same model (modes, nonlinearity) with some parameters changed."""
        return ArmModel(self.params.replace(**changes), self.n_modes, self.nonlinearity)

    # --- structure ----------------------------------------------------------------
    def _split(self, x):
        x = np.asarray(x)
        n = self.n_modes
        return (x[0], x[1], x[2:2 + n], x[n + 2], x[n + 3], x[n + 4:2 * n + 4])

    def mass_matrix(self, x) -> np.ndarray:
        """The (n+2)x(n+2) generalised mass matrix M(q) of coordinates (theta_M, theta_J, q)."""
        _, _, q, *_ = self._split(x)
        n = self.n_modes
        M = np.zeros((n + 2, n + 2), dtype=np.result_type(q, float))
        M[0, 0] = self.params.motor_inertia
        M[1, 1] = self.I0 + q @ self.C @ q
        M[1, 2:] = M[2:, 1] = self.h
        M[2:, 2:] = np.eye(n)
        return M

    def velocity_forces(self, x) -> np.ndarray:
        """Coriolis / centrifugal terms c(q, dq) on the left side: M ddq + c + ... = Q."""
        _, _, q, _, dth, dq = self._split(x)
        c = np.zeros(self.n_modes + 2, dtype=np.result_type(q, dq, float))
        c[1] = 2.0 * dth * (q @ self.C @ dq)
        c[2:] = -dth**2 * (self.C @ q)
        return c

    def stiffness_matrix(self) -> np.ndarray:
        """Constant stiffness of V: diag-blocks of the gear spring and the modes."""
        p = self.params
        n = self.n_modes
        K = np.zeros((n + 2, n + 2))
        K[0, 0] = p.gear_stiffness / p.gear_ratio**2
        K[0, 1] = K[1, 0] = -p.gear_stiffness / p.gear_ratio
        K[1, 1] = p.gear_stiffness
        K[2:, 2:] = np.diag(self.omega2)
        return K

    def damping_matrix(self) -> np.ndarray:
        """Viscous damping: gear (on d delta/dt), motor shaft, and modal 2 zeta omega."""
        p = self.params
        n = self.n_modes
        D = np.zeros((n + 2, n + 2))
        cj, N = p.joint_damping, p.gear_ratio
        D[0, 0] = cj / N**2 + p.motor_damping
        D[0, 1] = D[1, 0] = -cj / N
        D[1, 1] = cj
        D[2:, 2:] = np.diag(self.modal_c)
        return D

    # --- dynamics -------------------------------------------------------------------
    def accelerations(self, x, tau_M=0.0, tau_J=0.0) -> np.ndarray:
        """ddtheta_M, ddtheta_J, ddq at state x (works on complex input for complex-step)."""
        p = self.params
        thm, thj, q, dthm, dthj, dq = self._split(x)
        N = p.gear_ratio
        delta = thm / N - thj
        ddelta = dthm / N - dthj
        f_gear = p.gear_stiffness * delta + p.joint_damping * ddelta
        acc_m = (tau_M - f_gear / N - p.motor_damping * dthm) / p.motor_inertia
        Cq = self.C @ q
        m11 = self.I0 + q @ Cq
        f1 = f_gear + tau_J - 2.0 * dthj * (Cq @ dq)
        f2 = dthj**2 * Cq - self.omega2 * q - self.modal_c * dq
        acc_j = (f1 - self.h @ f2) / (m11 - self.h @ self.h)
        acc_q = f2 - self.h * acc_j
        out = np.empty(self.n_modes + 2, dtype=np.result_type(acc_m, acc_j, acc_q))
        out[0] = acc_m
        out[1] = acc_j
        out[2:] = acc_q
        return out

    def rhs(self, t, x, tau_M=0.0, tau_J=0.0) -> np.ndarray:
        """dx/dt of the first-order system (signature of ``scipy.integrate.solve_ivp``)."""
        x = np.asarray(x)
        nd = self.n_modes + 2
        return np.concatenate([x[nd:], self.accelerations(x, tau_M, tau_J)])

    def energy(self, x) -> float:
        """Total mechanical energy T + V in J."""
        p = self.params
        thm, thj, q, dthm, dthj, dq = self._split(x)
        delta = thm / p.gear_ratio - thj
        T = 0.5 * (p.motor_inertia * dthm**2 + (self.I0 + q @ self.C @ q) * dthj**2
                   + dq @ dq) + dthj * (self.h @ dq)
        V = 0.5 * (p.gear_stiffness * delta**2 + self.omega2 @ q**2)
        return float(T + V)

    # --- outputs --------------------------------------------------------------------
    def tip_deflection(self, x) -> np.ndarray:
        """u(L, t) in m, for a state or an array of states (last axis = state)."""
        x = np.asarray(x)
        return x[..., 2:2 + self.n_modes] @ self.modes.tip

    def root_strain(self, x) -> np.ndarray:
        """Bending strain at the beam surface at the root, (h/2) u''(0): what gauges read."""
        x = np.asarray(x)
        return 0.5 * self.params.thickness * (x[..., 2:2 + self.n_modes] @ self.modes.root_curvature)

    def tip_position(self, x) -> np.ndarray:
        """Tip coordinates (X, Y) in the plane, m, shape (..., 2).

        Uses the axial foreshortening -q^T D q / 2 for the stiffened model.
        """
        x = np.asarray(x)
        q = x[..., 2:2 + self.n_modes]
        th = x[..., 1]
        u = q @ self.modes.tip
        ax = np.full_like(u, self.params.length)
        if self.nonlinearity == "stiffened":
            ax = ax - 0.5 * np.einsum("...i,ij,...j->...", q, self.modes.slope_gram, q)
        return np.stack([ax * np.cos(th) - u * np.sin(th), ax * np.sin(th) + u * np.cos(th)],
                        axis=-1)

    def deflection(self, x, xs) -> np.ndarray:
        """Beam deflection u(x_s) at stations xs (m) for state x."""
        return np.asarray(x)[2:2 + self.n_modes] @ self.modes.shape(xs)

    # --- linear analysis ------------------------------------------------------------
    def rest_state(self, theta_J: float = 0.0) -> np.ndarray:
        x = np.zeros(self.layout.size)
        x[1] = theta_J
        x[0] = self.params.gear_ratio * theta_J
        return x

    def linearize(self, x0=None, tau_M: float = 0.0, tau_J: float = 0.0):
        """State-space (A, B) of dx/dt = f(x, tau_M) about (x0, tau_M).

        Uses complex-step differentiation, exact to rounding (no step-size trade-off).
        B has one column, the motor torque.
        """
        x0 = self.rest_state() if x0 is None else np.asarray(x0, dtype=float)
        ns = self.layout.size
        hstep = 1e-30
        A = np.empty((ns, ns))
        for j in range(ns):
            xc = x0.astype(complex)
            xc[j] += 1j * hstep
            A[:, j] = self.rhs(0.0, xc, tau_M, tau_J).imag / hstep
        B = (self.rhs(0.0, x0.astype(complex), tau_M + 1j * hstep, tau_J).imag / hstep)
        return A, B.reshape(-1, 1)

    def chain_frequencies(self, motor_locked: bool = False, hub_speed: float = 0.0):
        """Undamped natural frequencies (rad/s) of the whole chain, ascending.

        Free chain: the rigid-body mode (0 rad/s) is left out.  With the motor locked,
        theta_M is held at zero.  ``hub_speed`` linearises about a steady spin, where
        the modal stiffness becomes Omega^2 - hub_speed^2 C (softening for "paper",
        stiffening for "stiffened").
        """
        M = self.mass_matrix(self.rest_state())
        K = self.stiffness_matrix()
        K[2:, 2:] -= hub_speed**2 * self.C
        if motor_locked:
            M, K = M[1:, 1:], K[1:, 1:]
        w2 = scipy.linalg.eigh(K, M, eigvals_only=True)
        w2 = np.sort(w2)
        if not motor_locked:
            w2 = w2[1:]  # rigid-body mode
        return np.sign(w2) * np.sqrt(np.abs(w2))

    @cached_property
    def max_frequency(self) -> float:
        """Fastest free-chain frequency at rest, rad/s; sets the integrator step."""
        return float(self.chain_frequencies().max())

    @property
    def slow_inertia(self) -> float:
        """I_0 + N^2 J_M: the rigid arm's inertia seen at the joint (slow model, eq. 22)."""
        p = self.params
        return self.I0 + p.gear_ratio**2 * p.motor_inertia
