r"""The arm's equations of motion: motor, harmonic drive and link.

Coordinates :math:`(\theta_M, \theta_J, q_1..q_n)`, with the harmonic-drive deflection
:math:`\delta = \theta_M/N - \theta_J`; the link coordinates are
:math:`g = (\theta_J, q)`.  With mass-normalised clamped-mass modes

.. math::

    T = \tfrac12 J_M\dot\theta_M^2 + \tfrac12\dot g^T M(q)\dot g, \qquad
    V = \tfrac12 K\delta^2 + V_b(q), \qquad V_b = \tfrac12 q^T\Omega^2 q + V_4(q) ,

    J_M\ddot\theta_M = \tau_M - \frac{K\delta + c_J\dot\delta}{N} - c_M\dot\theta_M ,

and the link equations :math:`M(q)\ddot g + c(q, \dot g) = (K\delta + c_J\dot\delta +
\tau_J,\ -\partial V_b/\partial q - 2Z\Omega\dot q)`.  The link block :math:`M(q)`, its
velocity forces :math:`c` and the bending energy :math:`V_b` are those of the
``nonlinearity`` option, each a link model of :mod:`flexarm.arm.link`; what can be read off
the state is in :mod:`flexarm.arm.outputs`, the linearisation in :mod:`flexarm.arm.linear`.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from . import kernel, linear, outputs
from .link import Link, make_link
from .modes import ModeSet, clamped_mass_modes
from .parameters import TABLE_I, ArmParameters
from .quadrature import BendingPoints, MassPoints
from .state import StateLayout

__all__ = ["ArmModel"]


class ArmModel:
    """The full nonlinear n-mode plant of the paper's arm.

    Parameters
    ----------
    params : ArmParameters
        Physical parameters (default Table I, density corrected).
    n_modes : int
        Number of assumed clamped-mass modes (1 to 40).
    nonlinearity : {"elastica", "stiffened", "stiffened_second_order", "paper", "linear"}
        Which kinetic- and elastic-energy model to use (:mod:`flexarm.arm.link`); the
        default ``"elastica"`` is geometrically exact (``docs/elastica.md``).

    Notes
    -----
    State vector ``x = [theta_M, theta_J, q_1..q_n, dtheta_M, dtheta_J, dq_1..dq_n]``.
    Inputs are the motor torque ``tau_M`` (N m, motor side) and an optional external
    torque on the joint ``tau_J`` (N m).

    ``C`` is the coefficient of ``1/2 q^T C q dtheta_J^2`` in the kinetic energy of the
    quadratic models; for ``"stiffened"`` and ``"elastica"`` it is that of their
    second-order expansion (M_u - G), which fixes the linearisation about a steady spin.

    The bending energy is :meth:`bending_energy`: ``1/2 q^T Omega^2 q`` for the three
    quadratic models and, exactly, for ``"elastica"`` (its curvature is alpha' =
    phi''.q), plus the quartic curvature term ``1/2 int EI u''^2 u'^2`` for
    ``"stiffened"`` (:attr:`bending`).  :meth:`stiffness_matrix` is its constant
    (linear) part and :meth:`potential_forces` the whole gradient of V.
    """

    def __init__(self, params: ArmParameters = TABLE_I, n_modes: int = 2,
                 nonlinearity: str = "elastica", modes: ModeSet | None = None):
        self.params = params
        # a given basis (with_payload): the shapes of another payload, this arm's masses
        self.modes: ModeSet = clamped_mass_modes(params, n_modes) if modes is None else modes
        self.link: Link = make_link(nonlinearity, self.modes, params)
        self.nonlinearity = nonlinearity
        self.layout = StateLayout(self.modes.n)
        link = self.link
        self.zeta, self.I0, self.h = link.zeta, link.I0, link.h
        self.omega, self.omega2, self.C, self.modal_c = (link.omega, link.omega2, link.C,
                                                          link.modal_c)

    def __repr__(self):
        return (f"ArmModel(n_modes={self.n_modes}, nonlinearity={self.nonlinearity!r}, "
                f"tip_mass={self.params.tip_mass:g})")

    @property
    def n_modes(self) -> int:
        return self.modes.n

    def with_params(self, **changes) -> ArmModel:
        """The same model (modes, nonlinearity) with some parameters changed."""
        return ArmModel(self.params.replace(**changes), self.n_modes, self.nonlinearity)

    @property
    def points(self) -> MassPoints:
        """The link's mass points (beam Gauss points + tip) of the ``"stiffened"`` model."""
        return self.link.points

    @property
    def bending(self) -> BendingPoints:
        """Gauss points of the quartic bending energy of the ``"stiffened"`` model."""
        return self.link.bending

    @property
    def kernel_points(self):
        """(m, phi, D) of the mass points for the compiled kernel (``Link.kernel_points``)."""
        return self.link.kernel_points

    @property
    def kernel_bending(self):
        """(pb, pS), V_4 for the compiled kernel (``ForeshortenedLink.kernel_bending``);
        both empty unless ``"stiffened"``."""
        return self.link.kernel_bending

    def kernel_arrays(self, rigid: bool = False):
        """(sp, h, w2, mc, C, pm, pphi, pD, pb, pS, em, et, er, ex, ez, wk, nm): the model
        packed for the compiled kernels of :mod:`flexarm.arm.kernel`, which documents every
        slot (``rigid``: the slow model, eq. 22).

        ``pm``, ``pphi``, ``pD`` are the mass points of the ``"stiffened"`` model
        (:attr:`ArmModel.kernel_points`), ``pb``, ``pS`` its quartic bending energy
        (:attr:`ArmModel.kernel_bending`: bending points or their compressed form, one of
        them empty); ``em``, ``et``, ``er`` the ``"elastica"`` link on its nodes and ``ex``,
        ``ez`` its scratch.  The slots of the other kinds are empty arrays of the same
        dimensions, so that every kind types the same tuple and the loop compiles once.
        ``wk`` is the kernel's scratch space and ``nm`` the size marker
        (``flexarm.arm.kernel.size_marker``).  Build one tuple per simulation: the kernel
        writes into ``wk``, ``ex`` and ``ez``.
        """
        m = self
        p = m.params
        n = m.n_modes
        link = m.link
        kind = kernel.KIND_QUADRATIC if rigid else link.kernel_kind
        sp = np.zeros(kernel.SP_SIZE)
        sp[kernel.SP_JM] = p.motor_inertia
        sp[kernel.SP_K] = p.gear_stiffness
        sp[kernel.SP_N] = p.gear_ratio
        sp[kernel.SP_I0] = m.I0
        sp[kernel.SP_CJ] = p.joint_damping
        sp[kernel.SP_CM] = p.motor_damping
        sp[kernel.SP_MS] = m.slow_inertia
        sp[kernel.SP_RIGID] = 1.0 if rigid else 0.0
        sp[kernel.SP_HH] = float(m.h @ m.h)
        sp[kernel.SP_KIND] = float(kind)
        if kind == kernel.KIND_STIFFENED:
            pm, pphi, pD = (np.ascontiguousarray(a, dtype=float) for a in m.kernel_points)
            pb, pS = (np.ascontiguousarray(a, dtype=float) for a in m.kernel_bending)
        else:
            pm, pphi, pD = np.zeros(0), np.zeros((0, n)), np.zeros((0, n, n))
            pb, pS = np.zeros((0, 2 * n + 1)), np.zeros((0, n, n))
        nq = 0
        if kind == kernel.KIND_ELASTICA:
            Q = link.quadrature
            nq = Q.size
            # W = R^T R: W is SPD (a Gram matrix of the nodes' integration rows, S regular)
            R = np.linalg.cholesky(Q.W).T
            em, et, er = (np.ascontiguousarray(a, dtype=float) for a in (Q.dM, Q.P, R.T))
        else:
            em, et, er = np.zeros((0, 0)), np.zeros((0, n + 1)), np.zeros((0, 0))
        ex, ez = np.zeros((nq, 2 * n + 4)), np.zeros((nq, 2 * n + 4))
        return (sp, m.h.copy(), m.omega2.copy(), m.modal_c.copy(),
                np.ascontiguousarray(m.C), pm, pphi, pD, pb, pS, em, et, er, ex, ez,
                np.zeros(kernel.scratch_size(n, nq)), kernel.size_marker(n))

    # --- structure ----------------------------------------------------------------
    def _split(self, x):
        x = np.asarray(x)
        n = self.n_modes
        return (x[0], x[1], x[2:2 + n], x[n + 2], x[n + 3], x[n + 4:2 * n + 4])

    def bending_energy(self, q) -> float:
        """V_b(q) in J: 1/2 q^T Omega^2 q, plus 1/2 int EI u''^2 u'^2 dx for "stiffened"."""
        return self.link.bending_energy(q)

    def bending_force(self, q) -> np.ndarray:
        """dV_b/dq: Omega^2 q, plus the curvature term's gradient for "stiffened"."""
        return self.link.bending_force(q)

    def potential_forces(self, x) -> np.ndarray:
        """dV/d(theta_M, theta_J, q): ``stiffness_matrix() @ x[:n+2]`` plus, for
        "stiffened", the quartic bending term (zero in the other models)."""
        x = np.asarray(x)
        nd = self.n_modes + 2
        f = self.stiffness_matrix().astype(np.result_type(x, float)) @ x[:nd]
        f[2:] += self.link.curvature_terms(x[2:nd])[1]
        return f

    def mass_matrix(self, x) -> np.ndarray:
        """The (n+2)x(n+2) generalised mass matrix M(q) of coordinates (theta_M, theta_J, q)."""
        _, _, q, *_ = self._split(x)
        n = self.n_modes
        M = np.zeros((n + 2, n + 2), dtype=np.result_type(q, float))
        M[0, 0] = self.params.motor_inertia
        M[1:, 1:] = self.link.mass(q)
        return M

    def velocity_forces(self, x) -> np.ndarray:
        """Coriolis / centrifugal terms c(q, dq) on the left side: M ddq + c + ... = Q."""
        _, _, q, _, dth, dq = self._split(x)
        c = np.zeros(self.n_modes + 2, dtype=np.result_type(q, dq, float))
        c[1:] = self.link.velocity_forces(q, dth, dq)
        return c

    def stiffness_matrix(self) -> np.ndarray:
        """Constant stiffness of V (its Hessian at q = 0): the gear spring and Omega^2.

        For ``"stiffened"`` V also has the quartic curvature term: use
        :meth:`potential_forces` for the full dV/dx away from q = 0."""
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
        acc_j, acc_q = self.link.accelerations(q, dthj, dq, f_gear + tau_J)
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

    def kinetic_energy(self, x) -> float:
        """T in J."""
        _, _, q, dthm, dthj, dq = self._split(x)
        return float(0.5 * self.params.motor_inertia * dthm**2
                     + self.link.kinetic_energy(q, dthj, dq))

    def energy(self, x) -> float:
        """Total mechanical energy T + V in J, V = 1/2 K delta^2 + :meth:`bending_energy`."""
        p = self.params
        thm, thj, q, dthm, dthj, dq = self._split(x)
        delta = thm / p.gear_ratio - thj
        V = 0.5 * p.gear_stiffness * delta**2 + self.bending_energy(q)
        return float(self.kinetic_energy(x) + V)

    def rest_state(self, theta_J: float = 0.0) -> np.ndarray:
        """The arm at rest at joint angle theta_J (gear relaxed, beam straight)."""
        x = np.zeros(self.layout.size)
        x[1] = theta_J
        x[0] = self.params.gear_ratio * theta_J
        return x

    @property
    def slow_inertia(self) -> float:
        """I_0 + N^2 J_M: the rigid arm's inertia seen at the joint (slow model, eq. 22)."""
        p = self.params
        return self.I0 + p.gear_ratio**2 * p.motor_inertia

    # --- outputs (flexarm.arm.outputs) ----------------------------------------------
    def tip_deflection(self, x) -> np.ndarray:
        """u(L, t) in m, the tip's transverse coordinate in the hub frame, for a state or
        an array of states (last axis = state)."""
        return outputs.tip_deflection(self, x)

    def tip_axial(self, x) -> np.ndarray:
        """The tip's axial coordinate in the hub frame, m."""
        return outputs.tip_axial(self, x)

    def tip_slope(self, x) -> np.ndarray:
        """Angle of the beam's tangent at the tip relative to the hub, rad."""
        return outputs.tip_slope(self, x)

    def root_strain(self, x) -> np.ndarray:
        """Bending strain at the beam surface at the root, (h/2) u''(0): what gauges read."""
        return outputs.root_strain(self, x)

    def tip_position(self, x) -> np.ndarray:
        """Tip coordinates (X, Y) in the plane, m, shape (..., 2)."""
        return outputs.tip_position(self, x)

    def surface_strain(self, x, position: float = 0.0) -> np.ndarray:
        """Bending strain (h/2) u''(x_s) at the surface, ``position`` m from the root."""
        return outputs.surface_strain(self, x, position)

    def tip_acceleration(self, x, tau_M=0.0, tau_J=0.0):
        """Inertial tip acceleration normal to the beam, m/s^2 (a tip accelerometer)."""
        return outputs.tip_acceleration(self, x, tau_M, tau_J)

    def deflection(self, x, xs) -> np.ndarray:
        """The beam's transverse coordinate at stations xs (m) for a state or an array of
        states (:func:`outputs.deflection`)."""
        return outputs.deflection(self, x, xs)

    def beam_position(self, x, xs) -> np.ndarray:
        """Plane coordinates (X, Y) of the beam at stations xs (m), shape (..., len(xs), 2),
        by the link's kinematics like :meth:`tip_position` (:func:`outputs.beam_position`)."""
        return outputs.beam_position(self, x, xs)

    # --- linear analysis (flexarm.arm.linear) ---------------------------------------
    def linearize(self, x0=None, tau_M: float = 0.0, tau_J: float = 0.0):
        """State-space (A, B) about (x0, tau_M) by complex step (:func:`linear.linearize`)."""
        return linear.linearize(self, x0, tau_M, tau_J)

    def statespace(self, x0=None, tau_M: float = 0.0, outputs=None, sample_time=None,
                   strain_position: float = 0.0):
        """The linearised arm as a named python-control ``StateSpace`` with the rig's
        outputs, continuous or ZOH-sampled (:func:`linear.statespace`)."""
        return linear.statespace(self, x0, tau_M, outputs, sample_time, strain_position)

    def chain_frequencies(self, motor_locked: bool = False, hub_speed: float = 0.0):
        """Undamped natural frequencies (rad/s) of the whole chain, ascending
        (:func:`linear.chain_frequencies`)."""
        return linear.chain_frequencies(self, motor_locked, hub_speed)

    @cached_property
    def max_frequency(self) -> float:
        """Fastest free-chain frequency at rest, rad/s; sets the integrator step."""
        return float(self.chain_frequencies().max())

