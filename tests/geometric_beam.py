"""Geometrically exact reference of the whole drive chain (the fidelity tests' oracle).

Written from scratch with numpy / scipy.  It shares nothing with ``flexarm`` except the
parameter values: no mode shapes, no modal integrals, no equations of motion.

Formulation: a planar, inextensible, unshearable Euler elastica (Kirchhoff rod) clamped
to a rigid hub; the hub is driven by a motor through a torsional spring (the harmonic
drive, ratio N), and carries a point payload m_p with rotary inertia J_p at the tip.

* Coordinates ``q = (theta_M, theta_J, z_1..z_m)``.  The absolute angle of the beam's
  tangent at arc length s is ``psi(s) = theta_J + alpha(s)``; the relative angle
  ``alpha(s) = sum_j z_j chi_j(s)`` vanishes at s = 0 (clamped to the hub).
* The centre line is ``r(s) = int_0^s (cos psi, sin psi) ds'``: exact kinematics for any
  hub rotation and any slope, with no axial strain (inextensible) and no small-slope
  expansion.  The exact curvature of such a rod is ``dpsi/ds = alpha'(s)``.
* Energies, exact:

      T = 1/2 J_M dtheta_M^2 + 1/2 J_J dtheta_J^2 + 1/2 int rho A |dr/dt|^2 ds
          + 1/2 m_p |dr(L)/dt|^2 + 1/2 J_p (d psi(L)/dt)^2
      V = 1/2 K (theta_M/N - theta_J)^2 + 1/2 int EI alpha'(s)^2 ds .

* Lagrange's equations in the particle form ``sum_k m_k J_k^T (J_k ddq + dJ_k dq) = Q -
  dV/dq`` with ``J = dr/dq`` (exact for this scleronomic system), where
  ``dJ dq = -int_0^s (cos psi, sin psi) dpsi^2 ds'``.

Shape functions.  The curvature ``alpha'`` is first expanded in Legendre polynomials
``P_0..P_{n_legendre-1}`` of ``2s/L - 1`` (a p-version Ritz basis of the angle field, with
``int EI alpha'^2`` diagonal).  By default the ``n_shapes`` lowest clamped-beam modes of
that basis (the oracle's own linear eigenproblem, hub held, tip mass included) are kept
as the shape functions: they span the same functions as the first Legendre ones do, but
drop the spurious, very stiff top modes of a polynomial basis, which would otherwise set
the explicit integrator's step.  ``n_shapes=None`` keeps the raw Legendre basis.

Spatial integrals: Gauss-Legendre nodes; the nested integrals ``int_0^s`` through the
Legendre spectral integration matrix on those nodes (exact for polynomial integrands of
degree < n_quad).  The integrands (cos and sin of a polynomial) are entire, so both
converge exponentially.

Output matching flexarm's u(L): the tip's transverse coordinate in the hub-fixed frame,
``u_tip = int_0^L sin(alpha) ds``.

``bending="small_slope"`` replaces the exact bending energy by 1/2 int EI u''^2 with
u' = sin(alpha) (the elastic energy of a model written in the transverse displacement u,
as flexarm's are), keeping the exact kinematics and kinetic energy: a diagnostic that
separates the kinetic from the elastic geometric nonlinearity (docs/fidelity.md).

The module also holds the comparison harness shared by ``tests/test_fidelity.py`` and
``examples/fidelity_table.py``: the input cases, the runs of the oracle and of flexarm's
plant on identical sampled (zero-order-hold) torques, and the error measure.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.polynomial import legendre as npleg
from scipy.integrate import solve_bvp, solve_ivp
from scipy.optimize import minimize

__all__ = ["GeometricArm", "elastica_tip_load", "integrate_segments", "InputCase",
           "OPEN_LOOP_CASES", "TABLE_CASES", "paper_amplitude_case", "oracle_atol",
           "run_oracle", "run_flexarm", "percent_of_peak", "SpinUp", "SpinUpController",
           "run_spin_up_flexarm", "run_spin_up_oracle"]


def _legendre_values(xi, n_deg: int):
    """P_j(xi) and int_{-1}^{xi} P_j = (P_{j+1} - P_{j-1}) / (2j + 1), j < n_deg."""
    xi = np.asarray(xi)
    P = npleg.legvander(xi, n_deg)  # P_0..P_{n_deg}
    W = np.empty(xi.shape + (n_deg,), dtype=P.dtype)
    W[..., 0] = xi + 1.0
    for j in range(1, n_deg):
        W[..., j] = (P[..., j + 1] - P[..., j - 1]) / (2 * j + 1)
    return P[..., :n_deg], W


def _legendre_tables(n_quad: int, n_deg: int):
    """Gauss nodes/weights on [-1, 1] and the Legendre values of _legendre_values there."""
    xi, w = npleg.leggauss(n_quad)
    P, W = _legendre_values(xi, n_deg)
    return xi, w, P, W


class GeometricArm:
    """Motor -- gear spring -- hub -- geometrically exact (inextensible) beam -- payload.

    Parameters are plain numbers in SI units.  State
    ``x = [theta_M, theta_J, z_1..z_m, dtheta_M, dtheta_J, dz_1..dz_m]``.

    n_legendre : number of Legendre coefficients of the curvature alpha'(s).
    n_shapes : number of the basis' own clamped modes kept (None: the raw Legendre basis).
    n_quad : Gauss nodes of every spatial integral.
    """

    def __init__(self, length, ei, rho_a, tip_mass, tip_inertia, joint_inertia,
                 motor_inertia, gear_stiffness, gear_ratio, joint_damping=0.0,
                 motor_damping=0.0, n_legendre=14, n_shapes=8, n_quad=32,
                 bending="exact"):
        if bending not in ("exact", "small_slope"):
            raise ValueError(f"bending = {bending!r}: 'exact' or 'small_slope'")
        self.bending = bending
        self.L = float(length)
        self.ei = float(ei)
        self.rho_a = float(rho_a)
        self.m_p = float(tip_mass)
        self.J_p = float(tip_inertia)
        self.J_J = float(joint_inertia)
        self.J_M = float(motor_inertia)
        self.K = float(gear_stiffness)
        self.N = float(gear_ratio)
        self.c_J = float(joint_damping)
        self.c_M = float(motor_damping)
        self.n_quad = int(n_quad)
        nl = int(n_legendre)
        L = self.L
        xi, w, P, W = _legendre_tables(self.n_quad, max(self.n_quad, nl))
        self.s = 0.5 * L * (xi + 1.0)  # nodes on [0, L]
        self.w = 0.5 * L * w  # weights
        # spectral integration matrix (S f)_i = int_0^{s_i} f: interpolate f in P_0..P_{nq-1}
        # (coefficients (2j+1)/2 sum_i w_i P_j(xi_i) f_i, exact by Gauss) and integrate.
        nq = self.n_quad
        coef = (P[:, :nq] * w[:, None]).T * ((2 * np.arange(nq) + 1) / 2.0)[:, None]
        S = 0.5 * L * W[:, :nq] @ coef
        # Legendre shape functions of alpha: Phi_k(s) = (L/2) int_{-1}^{xi} P_{k-1}
        phi_leg = 0.5 * L * W[:, :nl]
        tip_leg = np.zeros(nl)
        tip_leg[0] = L  # int_{-1}^{1} P_{k-1} = 2 delta_{k1}
        k_leg = self.ei * L / (2.0 * np.arange(1, nl + 1) - 1.0)  # int EI alpha'^2
        # rows of the integration: the nodes, then the tip (int_0^L = the weights)
        Sx = np.vstack([S, self.w[None, :]])
        sqrt_mw = np.sqrt(np.concatenate([self.rho_a * self.w, [self.m_p]]))
        self._Sxw = sqrt_mw[:, None] * Sx  # mass-weighted integration rows
        if n_shapes is None:
            V = np.eye(nl)
        else:
            V = self._clamped_modes(phi_leg, tip_leg, k_leg)[:, :int(n_shapes)]
        self.V = V
        self.n_legendre = nl
        self.m = V.shape[1]
        self.ndof = self.m + 2
        self.Phi = phi_leg @ V  # (nq, m): alpha at the nodes
        self.Phi_d = P[:, :nl] @ V  # (nq, m): alpha' at the nodes
        self.Phi_tip = tip_leg @ V  # alpha(L)
        self.Kb = V.T @ (k_leg[:, None] * V)  # bending stiffness of z
        self.Kb = 0.5 * (self.Kb + self.Kb.T)
        # dpsi/d(theta_J, z) at the nodes (constant); the motor does not enter the beam
        self._B = np.hstack([np.ones((nq, 1)), self.Phi])
        b_tip = np.concatenate([[1.0], self.Phi_tip])
        nlk = self.m + 1
        self._M_const = np.zeros((self.ndof, self.ndof))
        self._M_const[0, 0] = self.J_M
        self._M_const[1, 1] = self.J_J
        self._M_const[1:, 1:] += self.J_p * np.outer(b_tip, b_tip)
        self._nlk = nlk

    def _clamped_modes(self, phi_leg, tip_leg, k_leg):
        """Mass-normalised modes of the beam clamped to a fixed hub, in the Legendre basis."""
        nl = phi_leg.shape[1]
        # linearised kinematics about the straight beam: dr_y/da = int_0^s Phi
        Sx = self._Sxw
        Jy = Sx @ phi_leg  # sqrt(m) * transverse displacement per coefficient
        M = Jy.T @ Jy + self.J_p * np.outer(tip_leg, tip_leg)
        w2, V = scipy.linalg.eigh(np.diag(k_leg), M)
        assert np.all(w2 > 0) and V.shape == (nl, nl)
        return V

    @classmethod
    def from_params(cls, p, **kw) -> GeometricArm:
        """From an object with flexarm.ArmParameters' fields (plain numbers only)."""
        if np.any(np.asarray(p.modal_damping, dtype=float) != 0.0):
            raise ValueError("the geometric oracle has no modal damping; use modal_damping=0")
        return cls(length=p.length, ei=p.bending_stiffness,
                   rho_a=p.density * p.width * p.thickness, tip_mass=p.tip_mass,
                   tip_inertia=p.tip_inertia, joint_inertia=p.joint_inertia,
                   motor_inertia=p.motor_inertia, gear_stiffness=p.gear_stiffness,
                   gear_ratio=p.gear_ratio, joint_damping=p.joint_damping,
                   motor_damping=p.motor_damping, **kw)

    @property
    def size(self) -> int:
        return 2 * self.ndof

    # --- dynamics -------------------------------------------------------------------
    def _link(self, q, dq):
        """sqrt(m)-weighted J = dr/d(theta_J, z), two rows per point, and dJ dq likewise."""
        psi = q[1] + self.Phi @ q[2:]
        dpsi = dq[1] + self.Phi @ dq[2:]
        c, s = np.cos(psi), np.sin(psi)
        B = self._B
        # d r / d g_k (s) = int_0^s (-sin psi, cos psi) dpsi/dg_k
        E = np.concatenate([-s[:, None] * B, c[:, None] * B], axis=1)
        Jw = (self._Sxw @ E).reshape(-1, self._nlk)
        d2 = dpsi * dpsi
        cw = -(self._Sxw @ np.stack([c * d2, s * d2], axis=1)).reshape(-1)
        return Jw, cw

    def mass_matrix(self, q) -> np.ndarray:
        q = np.asarray(q)
        Jw, _ = self._link(q, np.zeros_like(q))
        M = self._M_const.astype(Jw.dtype)
        M[1:, 1:] += Jw.T @ Jw
        return M

    def accelerations(self, x, tau_M=0.0, tau_J=0.0) -> np.ndarray:
        """(ddtheta_M, ddtheta_J, ddz); works on complex input (complex-step)."""
        x = np.asarray(x)
        nd = self.ndof
        q, dq = x[:nd], x[nd:]
        delta = q[0] / self.N - q[1]
        ddelta = dq[0] / self.N - dq[1]
        f_gear = self.K * delta + self.c_J * ddelta
        Jw, cw = self._link(q, dq)
        M = Jw.T @ Jw + self._M_const[1:, 1:]
        f = -(Jw.T @ cw)
        f[0] += f_gear + tau_J
        f[1:] -= self._elastic_force(q[2:])
        out = np.empty(nd, dtype=f.dtype)
        out[0] = (tau_M - f_gear / self.N - self.c_M * dq[0]) / self.J_M
        out[1:] = np.linalg.solve(M, f)
        return out

    def rhs(self, t, x, tau_M=0.0, tau_J=0.0) -> np.ndarray:
        x = np.asarray(x)
        return np.concatenate([x[self.ndof:], self.accelerations(x, tau_M, tau_J)])

    def _elastic_force(self, z):
        """dV_bend/dz.  ``"small_slope"``: the bending energy 1/2 int EI u''^2 of a model
        whose u is the transverse displacement (u' = sin alpha, u'' = cos(alpha) alpha'),
        instead of the exact 1/2 int EI alpha'^2: a diagnostic, to separate kinetic from
        elastic geometric nonlinearity."""
        if self.bending == "exact":
            return self.Kb @ z
        al = self.Phi @ z
        ald = self.Phi_d @ z
        c, s = np.cos(al), np.sin(al)
        return self.ei * ((c * c * ald * self.w) @ self.Phi_d
                          - (c * s * ald * ald * self.w) @ self.Phi)

    def bending_energy(self, z) -> float:
        z = np.asarray(z, dtype=float)
        if self.bending == "exact":
            return float(0.5 * z @ self.Kb @ z)
        u2 = np.cos(self.Phi @ z) * (self.Phi_d @ z)
        return float(0.5 * self.ei * (u2 * u2) @ self.w)

    def energy(self, x) -> float:
        """T + V in J."""
        x = np.asarray(x, dtype=float)
        q, dq = x[:self.ndof], x[self.ndof:]
        T = 0.5 * dq @ self.mass_matrix(q) @ dq
        V = 0.5 * self.K * (q[0] / self.N - q[1]) ** 2 + self.bending_energy(q[2:])
        return float(T + V)

    # --- outputs --------------------------------------------------------------------
    def _alpha(self, x):
        return np.asarray(x)[..., 2:self.ndof] @ self.Phi.T

    def alpha_at(self, s, z) -> np.ndarray:
        """alpha(s) at any arc lengths s (m), for shape coordinates z (real or complex)."""
        _, W = _legendre_values(2.0 * np.asarray(s, float) / self.L - 1.0, self.n_legendre)
        return (0.5 * self.L * W @ self.V) @ z

    def tip_deflection(self, x) -> np.ndarray:
        """Transverse tip coordinate in the hub-fixed frame, int_0^L sin(alpha) ds (m)."""
        return np.sin(self._alpha(x)) @ self.w

    def tip_axial(self, x) -> np.ndarray:
        """Axial tip coordinate in the hub frame, int_0^L cos(alpha) ds (m)."""
        return np.cos(self._alpha(x)) @ self.w

    def tip_slope(self, x) -> np.ndarray:
        """alpha(L): the tip tangent's angle to the hub axis (rad)."""
        return np.asarray(x)[..., 2:self.ndof] @ self.Phi_tip

    def rest_state(self, theta_J=0.0) -> np.ndarray:
        x = np.zeros(self.size)
        x[0] = self.N * theta_J
        x[1] = theta_J
        return x

    def state_with_tip_deflection(self, u_tip: float, theta_J=0.0) -> np.ndarray:
        """A rest state bent along the first shape to the given hub-frame tip deflection."""
        x = self.rest_state(theta_J)
        x[2] = 1e-6
        z1 = 1e-6 * u_tip / float(self.tip_deflection(x))  # first-order estimate
        for _ in range(30):  # Newton on the exact (nonlinear) tip deflection
            x[2] = z1
            ut = float(self.tip_deflection(x))
            dz = 1e-7 * max(abs(z1), 1e-3)
            x[2] = z1 + dz
            du = (float(self.tip_deflection(x)) - ut) / dz
            z1 -= (ut - u_tip) / du
        x[2] = z1
        return x

    # --- checks -----------------------------------------------------------------------
    def chain_frequencies(self, motor_locked=False) -> np.ndarray:
        """Natural frequencies (rad/s, ascending) of the chain linearised about rest.

        From the *nonlinear* accelerations by complex-step differentiation (ddq = -A q
        about rest), so they test the nonlinear code.  Free chain: the rigid-body mode is
        left out; motor locked: theta_M = 0.
        """
        x0 = self.rest_state()
        nd = self.ndof
        h = 1e-30
        A = np.empty((nd, nd))
        for j in range(nd):
            xc = x0.astype(complex)
            xc[j] += 1j * h
            A[:, j] = -self.accelerations(xc).imag / h
        if motor_locked:
            A = A[1:, 1:]
        lam = np.sort(np.linalg.eigvals(A).real)
        if not motor_locked:
            assert abs(lam[0]) < 1e-6 * lam[-1]
            lam = lam[1:]
        return np.sign(lam) * np.sqrt(np.abs(lam))

    def spin_frequencies(self, hub_speed: float) -> np.ndarray:
        """Frequencies (rad/s, ascending) of small motions about a steady spin.

        The straight beam turning at ``hub_speed`` is a relative equilibrium, and the
        equations do not depend on the hub angle, so the Jacobian of the *nonlinear* rhs
        there (complex step) is constant; its eigenvalues +-i omega are returned (the
        rigid rotation's zero eigenvalues are left out).
        """
        x0 = self.rest_state()
        x0[self.ndof] = self.N * hub_speed
        x0[self.ndof + 1] = hub_speed
        n = self.size
        h = 1e-30
        A = np.empty((n, n))
        for j in range(n):
            xc = x0.astype(complex)
            xc[j] += 1j * h
            A[:, j] = self.rhs(0.0, xc).imag / h
        ev = np.linalg.eigvals(A)
        scale = np.abs(ev).max()
        assert np.all(np.abs(ev.real) < 1e-6 * scale), "not neutrally stable"
        return np.sort(ev.imag[ev.imag > 1e-6 * scale])

    def static_tip_load(self, force: float):
        """Static shape, hub held at theta_J = 0, under a dead tip load ``force`` (N)
        perpendicular to the undeformed beam.  Returns the tip (axial, transverse) in m."""

        def fun(z):
            alpha = self.Phi @ z
            y = np.sin(alpha) @ self.w
            dy = (np.cos(alpha) * self.w) @ self.Phi
            return self.bending_energy(z) - force * y, self._elastic_force(z) - force * dy

        res = minimize(fun, np.zeros(self.m), jac=True, method="BFGS",
                       options={"gtol": 1e-12, "maxiter": 20000})
        alpha = self.Phi @ res.x
        return float(np.cos(alpha) @ self.w), float(np.sin(alpha) @ self.w)


def elastica_tip_load(length: float, ei: float, force: float):
    """Reference: the cantilever elastica under a dead tip load, by collocation (solve_bvp).

    psi'' = -(P/EI) cos psi, psi(0) = 0, psi'(L) = 0; tip = int_0^L (cos psi, sin psi) ds.
    Returns the tip (axial, transverse) in m.
    """

    def f(s, y, k):
        return np.vstack([y[1], -k * np.cos(y[0]), np.cos(y[0]), np.sin(y[0])])

    def bc(ya, yb):
        return np.array([ya[0], yb[1], ya[2], ya[3]])

    s = np.linspace(0.0, length, 401)
    y = np.zeros((4, s.size))
    y[2] = s
    for k in np.linspace(0.0, force / ei, 6)[1:]:  # continuation in the load
        sol = solve_bvp(lambda s, y, k=k: f(s, y, k), bc, s, y, tol=1e-10,
                        max_nodes=100000)
        assert sol.success, sol.message
        s, y = sol.x, sol.y
    return float(y[2, -1]), float(y[3, -1])


# --- integration --------------------------------------------------------------------
def integrate_segments(rhs, x0, edges, torques, rtol=1e-10, atol=1e-9, method="DOP853"):
    """Integrate dx/dt = rhs(t, x, tau_k) over [edges[k], edges[k+1]] with tau_k held.

    ``torques`` is a sequence (tau_k) or a callable ``tau(t_k, x_k)`` evaluated at each
    edge (a sampled-data controller).  solve_ivp restarts at every edge, where the torque
    is discontinuous, carrying the step size over.  Returns the states at the edges,
    shape (len(edges), size), and the torques.  ``atol`` may be an array.
    """
    x = np.array(x0, dtype=float)
    out = np.empty((len(edges), x.size))
    taus = np.empty(len(edges) - 1)
    out[0] = x
    h = None
    for k in range(len(edges) - 1):
        ta, tb = float(edges[k]), float(edges[k + 1])
        tau = float(torques(ta, x) if callable(torques) else torques[k])
        taus[k] = tau
        sol = solve_ivp(lambda t, y, tau=tau: rhs(t, y, tau), (ta, tb), x, method=method,
                        rtol=rtol, atol=atol, first_step=None if h is None else min(h, tb - ta))
        if sol.status != 0 or not np.all(np.isfinite(sol.y[:, -1])):
            raise RuntimeError(f"integration failed at t = {ta:g}: {sol.message}")
        x = sol.y[:, -1]
        out[k + 1] = x
        if sol.t.size >= 3:
            h = float(sol.t[-2] - sol.t[-3])  # the last full step
    return out, taus


# --- the comparison harness -----------------------------------------------------------
@dataclass(frozen=True)
class InputCase:
    """An open-loop motor torque tau_M(t), applied as a zero-order hold of period ``sample``.

    ``kind = "bang-bang"``: +amplitude for ``time1``, -amplitude for ``time1``, then 0.
    ``kind = "sine"``: amplitude sin(2 pi t / time1) (``time1`` is the period).
    ``kind = "blended-sine"`` (issue 13, the paper's amplitude): the hub driven from rest
    onto the paper's task theta*(t) = A sin(2 pi t / T), ``amplitude`` A in rad and
    ``time1`` the period T, by the inverse dynamics of the rigid arm (eq. 22),
    tau_M = (I_0 + N^2 J_M) ddtheta* / N (``inertia`` and ``ratio``), with
    theta* = A sin(2 pi t / T) b(t), b = 10 r^3 - 15 r^4 + 6 r^5, r = min(t / T, 1): the
    lowest-order blend that starts at rest with zero and continuous torque, over one
    period of the task.  The rigid model ignores the beam, so the hub lands on the
    sinusoid only to within the flexible response (5.6 % of A at A = 2 rad); the torque is
    the same for every model compared, which is all the comparison needs.
    flexarm and the oracle receive the same held samples, taken at the middle of each
    sample interval (the bang-bang switches fall on sample instants, so it is exact).
    """

    name: str
    kind: str
    amplitude: float  # N m, motor side (rad at the hub for "blended-sine")
    time1: float  # s
    duration: float  # s
    sample: float = 1e-3  # s
    inertia: float = 0.0  # "blended-sine": the rigid arm's I_0 + N^2 J_M, kg m^2
    ratio: float = 1.0  # "blended-sine": the gear ratio N

    def reference(self, t):
        """"blended-sine": theta*(t), its rate and its acceleration."""
        t = np.asarray(t, float)
        T = self.time1
        r = np.clip(t / T, 0.0, 1.0)
        inside = (t < T).astype(float)
        b = 10 * r**3 - 15 * r**4 + 6 * r**5
        db = inside * (30 * r**2 - 60 * r**3 + 30 * r**4) / T
        ddb = inside * (60 * r - 180 * r**2 + 120 * r**3) / T**2
        w = 2.0 * np.pi / T
        s, c = self.amplitude * np.sin(w * t), self.amplitude * np.cos(w * t)
        return s * b, w * c * b + s * db, -w * w * s * b + 2 * w * c * db + s * ddb

    def torque(self, t):
        t = np.asarray(t, float)
        if self.kind == "bang-bang":
            return np.where(t < self.time1, self.amplitude,
                            np.where(t < 2.0 * self.time1, -self.amplitude, 0.0))
        if self.kind == "sine":
            return self.amplitude * np.sin(2.0 * np.pi * t / self.time1)
        if self.kind == "blended-sine":
            return self.inertia * self.reference(t)[2] / self.ratio
        raise ValueError(self.kind)

    @property
    def n_samples(self) -> int:
        return round(self.duration / self.sample)

    @property
    def times(self) -> np.ndarray:
        """Sample instants, n_samples + 1 of them (the last one ends the run)."""
        return np.arange(self.n_samples + 1) * self.sample

    @property
    def held(self) -> np.ndarray:
        """The torque held over [t_k, t_k+1), k = 0..n_samples-1."""
        return self.torque((np.arange(self.n_samples) + 0.5) * self.sample)

    def describe(self) -> str:
        a = f"{self.amplitude:g}"
        if self.kind == "blended-sine":
            return (f"hub from rest onto {a} sin(2 pi t / {self.time1:g} s) rad, rigid inverse "
                    f"dynamics, quintic blend over {self.time1:g} s; {self.duration:g} s")
        if self.kind == "bang-bang":
            return (f"tau_M = +{a} N m for {self.time1:g} s, -{a} N m for {self.time1:g} s, "
                    f"then 0; {self.duration:g} s")
        return f"tau_M = {a} sin(2 pi t / {self.time1:g} s) N m; {self.duration:g} s"


# The rigid arm's joint-side inertia is I_0 + N^2 J_M = 0.241 kg m^2, so a motor torque
# tau accelerates the hub by 415 tau rad/s^2.  Peak hub speeds: bang-bang 1.7 / 3.3 /
# 6.6 rad/s at t = 0.5 s; sine 2.6 / 10.5 rad/s at t = 1 s (omega_1 = 19.8 rad/s).
TABLE_CASES = (
    InputCase("bang-bang small", "bang-bang", 0.0075, 0.5, 2.0),
    InputCase("bang-bang", "bang-bang", 0.015, 0.5, 2.0),
    InputCase("bang-bang large", "bang-bang", 0.03, 0.5, 2.0),
    InputCase("sine small", "sine", 0.01, 2.0, 2.0),
    InputCase("sine", "sine", 0.04, 2.0, 2.0),
)
#: the two cases the tests assert on
OPEN_LOOP_CASES = (TABLE_CASES[1], TABLE_CASES[4])


def paper_amplitude_case(params, amplitude: float = 2.0, name: str = "paper amplitude",
                         duration: float = 1.5) -> InputCase:
    """Issue 13's case: the hub onto amplitude sin(2 pi t) (the paper's task is 2 rad),
    1.5 s (one period of blend, half a period on the sinusoid).  The oracle's peaks at
    2 rad: 182 mm at the tip (26 % of L) and 12.2 rad/s; at 2.5 rad 228 mm and 15.4 rad/s.
    Peak motor torque 0.21 N m (0.26)."""
    inertia = params.hub_inertia_rigid + params.gear_ratio**2 * params.motor_inertia
    return InputCase(name, "blended-sine", amplitude, 1.0, duration, inertia=inertia,
                     ratio=params.gear_ratio)


def oracle_atol(arm: GeometricArm, scale: float = 1e-6) -> np.ndarray:
    """Absolute tolerances per state: hub angle ``scale`` rad, motor N times that, the
    shape coordinates (tip ~ 1.8 z m) 1e-2 scale, rates ten times their coordinate's."""
    a = np.full(arm.size, scale)
    a[0] = scale * arm.N
    a[2:arm.ndof] = scale * 1e-2
    a[arm.ndof:] = 10.0 * a[:arm.ndof]
    return a


def run_oracle(arm: GeometricArm, case: InputCase, rtol=1e-9, atol_scale=1e-6):
    """The oracle on the held torque of ``case``: dict of t, theta_J, u_tip, x, seconds."""
    t0 = time.perf_counter()
    X, _ = integrate_segments(arm.rhs, arm.rest_state(), case.times, case.held, rtol=rtol,
                              atol=oracle_atol(arm, atol_scale))
    return {"t": case.times, "theta_J": X[:, 1], "u_tip": arm.tip_deflection(X),
            "dtheta_J": X[:, arm.ndof + 1], "x": X, "seconds": time.perf_counter() - t0}


def run_flexarm(params, n_modes: int, nonlinearity: str, case: InputCase,
                method: str = "simulate", integrator=None):
    """flexarm's plant on the held torque of ``case``.

    ``method="simulate"``: ``flexarm.simulate`` (the compiled loop, ``integrator`` or the
    model's default one: ETD4 for "elastica" and "linear", RK4 otherwise) with
    ``flexarm.OpenLoop``; ``"solve_ivp"``: scipy DOP853 (rtol 1e-9) on ``ArmModel.rhs``,
    restarted at each sample.  Returns a dict like :func:`run_oracle`, with ``ok`` False
    and ``message`` set if the model failed (diverged or raised).
    """
    import flexarm as fa

    t0 = time.perf_counter()
    out = {"t": case.times, "ok": True, "message": ""}
    try:
        model = fa.ArmModel(params, n_modes, nonlinearity)
        if method == "simulate":
            # table times a quarter sample early: the ZOH lookup at t_k is then robust
            tab_t = np.maximum(case.times[:-1] - 0.25 * case.sample, 0.0)
            ctrl = fa.OpenLoop(tab_t, case.held, model, sample_time=case.sample)
            res = fa.simulate(fa.FlexiblePlant(model), ctrl, case.duration,
                              integrator=integrator, recorder=fa.Recorder(1.0 / case.sample))
            if not res.success:
                raise RuntimeError(res.message)
            if res.t.shape != case.times.shape or not np.allclose(res.t, case.times,
                                                                  atol=1e-9):
                raise RuntimeError("unexpected recording grid")
            X = res.y
        else:
            X, _ = integrate_segments(model.rhs, model.rest_state(), case.times, case.held,
                                      rtol=1e-9, atol=1e-10)
        out.update(theta_J=X[:, 1], u_tip=model.tip_deflection(X), x=X,
                   dtheta_J=X[:, model.layout.dtheta_J])
    except Exception as exc:  # a model option may fail (e.g. indefinite mass matrix)
        nan = np.full(case.times.size, np.nan)
        out.update(ok=False, message=f"{type(exc).__name__}: {exc}", theta_J=nan, u_tip=nan)
    out["seconds"] = time.perf_counter() - t0
    return out


def percent_of_peak(model_signal, oracle_signal) -> float:
    """max_t |model - oracle| / max_t |oracle|, in percent (inf if the model failed)."""
    d = np.asarray(model_signal) - np.asarray(oracle_signal)
    if not np.all(np.isfinite(d)):
        return math.inf
    return float(100.0 * np.max(np.abs(d)) / np.max(np.abs(oracle_signal)))


# --- spin-up --------------------------------------------------------------------------
@dataclass(frozen=True)
class SpinUp:
    """Drive the hub to ``speed`` (rad/s) along a smooth ramp of ``ramp`` s, then hold it.

    Speed tracking: the reference angle theta*(t) integrates the speed profile
    omega*(t) = speed (1 - cos(pi t / ramp)) / 2 (t < ramp), and the motor torque, updated
    every ``sample`` s and held, is a PD on the hub angle and speed as the motor encoder
    sees them (theta_M / N), with feedforward of the rigid-arm inertia I_r:

        tau_M = [I_r domega* + kp (theta* - theta_M/N) + kd (omega* - dtheta_M/N)] / N ,

    kp = I_r bw^2, kd = 1.8 I_r bw.  Measuring at the motor keeps the loop collocated
    (passive for the undamped chain); the same PD on the hub-side angle, across the gear
    spring, destabilises the gear mode.  The beam starts bent to ``seed_tip`` (m).
    """

    speed: float = 27.0
    ramp: float = 2.0
    duration: float = 4.0
    bandwidth: float = 10.0
    seed_tip: float = 1e-3
    sample: float = 1e-3

    def reference(self, t):
        T, W = self.ramp, self.speed
        if t < T:
            w = 0.5 * W * (1.0 - math.cos(math.pi * t / T))
            a = 0.5 * W * math.pi / T * math.sin(math.pi * t / T)
            th = 0.5 * W * (t - T / math.pi * math.sin(math.pi * t / T))
        else:
            w, a = W, 0.0
            th = 0.5 * W * T + W * (t - T)
        return th, w, a

    def torque(self, t, theta_M, dtheta_M, inertia, ratio):
        """Motor torque (N m) from the motor angle and rate."""
        th, w, a = self.reference(t)
        kp = inertia * self.bandwidth**2
        kd = 1.8 * inertia * self.bandwidth
        return (inertia * a + kp * (th - theta_M / ratio) + kd * (w - dtheta_M / ratio)) / ratio

    @property
    def times(self) -> np.ndarray:
        return np.arange(round(self.duration / self.sample) + 1) * self.sample


class SpinUpController:
    """:class:`SpinUp` as a flexarm controller (``sample_time``, ``reset``, ``step``)."""

    def __init__(self, spin: SpinUp, inertia: float, ratio: float, n_dof: int):
        self.spin = spin
        self.sample_time = spin.sample
        self.inertia = inertia
        self.ratio = ratio
        self.n_dof = n_dof

    def reset(self) -> None:
        pass

    def step(self, t, y) -> float:
        return self.spin.torque(t, y[0], y[self.n_dof], self.inertia, self.ratio)


def _spin_summary(t, u, speed, spin: SpinUp, ok: bool, message: str, seconds: float):
    hold = t >= spin.ramp
    return {"t": t, "u_tip": u, "dtheta_J": speed, "ok": ok, "message": message,
            "seconds": seconds, "max_u_hold": float(np.max(np.abs(u[hold]))) if hold.any()
            else math.inf}


def run_spin_up_flexarm(params, n_modes: int, nonlinearity: str, spin: SpinUp):
    """flexarm's plant (flexarm.simulate, the default integrator) under the :class:`SpinUp`
    PD."""
    import flexarm as fa

    t0 = time.perf_counter()
    model = fa.ArmModel(params, n_modes, nonlinearity)
    x0 = model.rest_state()
    x0[2] = spin.seed_tip / model.modes.tip[0]
    ctrl = SpinUpController(spin, model.slow_inertia, params.gear_ratio, model.layout.n_dof)
    res = fa.simulate(fa.FlexiblePlant(model), ctrl, spin.duration, x0=x0,
                      recorder=fa.Recorder(1.0 / spin.sample))
    u = model.tip_deflection(res.y)
    out = _spin_summary(res.t, u, res.y[:, model.layout.dtheta_J], spin, res.success,
                        res.message, time.perf_counter() - t0)
    out["x"] = res.y
    return out


def run_spin_up_oracle(arm: GeometricArm, spin: SpinUp, rtol=1e-9, atol_scale=1e-6):
    """The oracle under the same sampled :class:`SpinUp` PD (inertia: the rigid arm's)."""
    t0 = time.perf_counter()
    inertia = (arm.J_J + arm.rho_a * arm.L**3 / 3.0 + arm.m_p * arm.L**2 + arm.J_p
               + arm.N**2 * arm.J_M)
    x0 = arm.state_with_tip_deflection(spin.seed_tip)
    ndof = arm.ndof

    def law(t, x):
        return spin.torque(t, x[0], x[ndof], inertia, arm.N)

    X, _ = integrate_segments(arm.rhs, x0, spin.times, law, rtol=rtol,
                              atol=oracle_atol(arm, atol_scale))
    out = _spin_summary(spin.times, arm.tip_deflection(X), X[:, ndof + 1], spin, True, "",
                        time.perf_counter() - t0)
    out["x"] = X
    return out
