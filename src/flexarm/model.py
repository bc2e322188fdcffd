r"""Equations of motion of the flexible-joint / flexible-link arm.

Coordinates :math:`(\theta_M, \theta_J, q_1..q_n)`, with the harmonic-drive deflection
:math:`\delta = \theta_M/N - \theta_J`; the link coordinates are
:math:`g = (\theta_J, q)`.  With mass-normalised clamped-mass modes

.. math::

    T = \tfrac12 J_M\dot\theta_M^2 + \tfrac12\dot g^T M(q)\dot g, \qquad
    V = \tfrac12 K\delta^2 + V_b(q), \qquad V_b = \tfrac12 q^T\Omega^2 q + V_4(q) .

The link mass matrix :math:`M(q)` and the bending energy :math:`V_b` depend on the
``nonlinearity`` option (``docs/stiffening.md`` has the derivations):

* ``"stiffened"`` (the default): the geometrically consistent foreshortening model.  A
  point at :math:`x` sits at :math:`p = (a, b) = (x + s(x), u(x))` in the hub frame, with
  :math:`u = \phi(x)^Tq` and the axial foreshortening of the inextensible beam
  :math:`s(x) = -\tfrac12 q^T D(x) q`, :math:`D(x) = \int_0^x\phi'\phi'^T d\xi`.  The
  kinetic energy of hub, beam, payload (mass :math:`m_p` at :math:`p(L)`, rotary inertia
  :math:`J_p` turning with :math:`\theta_J + u'(L)`) is kept exactly:

  .. math::

      M(q) = J_J e_1e_1^T + \sum_k m_k J_k^TJ_k + J_p jj^T, \quad
      J_k = \begin{pmatrix} -b_k & -(D_kq)^T \\ a_k & \phi_k^T \end{pmatrix}, \quad
      j = (1, \phi'(L)),

  summed over Gauss-Legendre points of the beam (masses :math:`\rho A w_k`) and the tip
  (mass :math:`m_p`).  :math:`M(q)` is positive definite for every :math:`q`.  The
  bending energy is that of the exact curvature of the inextensible beam,
  :math:`\kappa = u''/\sqrt{1 - u'^2}` (:math:`x` is arc length, :math:`u' = \sin\alpha`),
  to the same fourth order in the deflection as the foreshortening kinematics:

  .. math::

      V_b = \tfrac12\int_0^L EI\,u''^2 (1 + u'^2)\,dx
          = \tfrac12 q^T\Omega^2 q + \tfrac12\sum_k c_k\,\kappa_k^2 s_k^2, \qquad
      \frac{\partial V_4}{\partial q}
          = \sum_k c_k\,(\kappa_k s_k^2\,\phi''_k + \kappa_k^2 s_k\,\phi'_k),

  with :math:`\kappa_k = \phi''(x_k)^Tq`, :math:`s_k = \phi'(x_k)^Tq` and
  :math:`c_k = EI\,w_k` at the Gauss-Legendre points of the beam
  (:func:`bending_points`); :math:`\int EI\phi''\phi''^T = \Omega^2` for these modes
  (the tip conditions are natural).  :math:`V_4` is quartic: the linearisation about
  :math:`q = 0` (also about a steady spin) is unchanged.  The undamped plant conserves
  :math:`T + V` exactly (geometric stiffening, Kane, Ryan & Banerjee 1987; curvature
  nonlinearity, Crespo da Silva & Glynn 1978);
* ``"stiffened_second_order"``: the same kinetic energy truncated to second order in
  :math:`(q, \dot q)`, :math:`M = [[I_0 + q^TCq, h^T], [h, I]]` with :math:`C = M_u - G`,
  :math:`G_{ij} = \int(\rho A (L^2 - x^2)/2 + m_p L)\phi_i'\phi_j' dx`.  Valid only while
  :math:`q^T(G - M_u)q` stays well below the hub's residual inertia :math:`I_0 - h^Th`
  (2.8e-4 kg m^2, about 7 cm of tip deflection along mode 1 but only a few mm along
  mode 2, for Table I with two modes): beyond that :math:`M` is indefinite;
* ``"paper"``: :math:`C = M_u = \int\rho A\phi\phi^T dx + m_p\phi(L)\phi(L)^T`, the
  classical model of eq. 6 (centrifugal softening only);
* ``"linear"``: :math:`C = 0`, the small-motion model.

The three quadratic models keep the small-slope bending energy
:math:`V_b = \tfrac12 q^T\Omega^2 q` (:math:`V_4 = 0`), and their Lagrange's equations are

.. math::

    J_M\ddot\theta_M = \tau_M - \frac{K\delta + c_J\dot\delta}{N} - c_M\dot\theta_M

    (I_0 + q^TCq)\ddot\theta_J + h^T\ddot q + 2\dot\theta_J\, q^TC\dot q
        = K\delta + c_J\dot\delta + \tau_J

    h\ddot\theta_J + \ddot q - \dot\theta_J^2 C q + 2Z\Omega\dot q + \Omega^2 q = 0 ,

and their link block ``[[m11, h^T], [h, I]]`` is solved in O(n) through its Schur
complement ``m11 - h^T h``.  For ``"stiffened"`` (d'Alembert, identical to Lagrange)

.. math::

    M(q)\ddot g + \sum_k m_k J_k^T A_{v,k}
        = \begin{pmatrix} K\delta + c_J\dot\delta + \tau_J \\
                          -\Omega^2 q - \partial V_4/\partial q - 2Z\Omega\dot q
          \end{pmatrix},

    A_v = (-\dot q^TD\dot q - 2\dot\theta_J\dot b - \dot\theta_J^2 a,\;
           2\dot\theta_J\dot a - \dot\theta_J^2 b),
    \quad \dot a = -(Dq)^T\dot q,\ \dot b = \phi^T\dot q,

the inertial acceleration of each point in the rotating basis being
:math:`J\ddot g + A_v`; the motor equation is the same.  To second order in
:math:`(q, \dot q)` these equations are those of ``"stiffened_second_order"``, and their
linearisation about a steady spin is the same.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.linalg

from .errors import ConfigError
from .modes import ModeSet, clamped_mass_modes, gauss_legendre
from .parameters import TABLE_I, ArmParameters

__all__ = ["ArmModel", "NONLINEARITIES", "StateLayout", "MassPoints", "foreshortening_points",
           "slope_integral", "compressed_points", "BendingPoints", "bending_points",
           "compressed_bending"]

#: the plant models (kinetic and bending energy), the default first
NONLINEARITIES = ("stiffened", "stiffened_second_order", "paper", "linear")


@dataclass(frozen=True)
class MassPoints:
    """A discrete mass distribution of the link for the foreshortening model.

    ``x`` (m), ``m`` (kg), ``phi[k] = phi(x_k)`` (n,) and ``D[k] = D(x_k)`` (n, n) with
    ``D(x) = int_0^x phi' phi'^T``.  Gauss-Legendre points of the beam (masses
    rho A w_k) followed by the tip (mass m_p).
    """

    x: np.ndarray
    m: np.ndarray
    phi: np.ndarray
    D: np.ndarray

    @property
    def size(self) -> int:
        return self.m.shape[0]


def slope_integral(modes: ModeSet, xs) -> np.ndarray:
    """D(x) = int_0^x phi'(xi) phi'(xi)^T dxi at each station, shape (len(xs), n, n).

    Nested Gauss-Legendre rule with as many points as the ModeSet's modal integrals
    (96 + 6 ceil(beta_L max)), exact to rounding for these entire functions.
    """
    xs = np.asarray(xs, dtype=float)
    npts = int(96 + 6 * np.ceil(modes.beta_L.max()))
    g, w = gauss_legendre(npts)
    s = 0.5 * xs[:, None] * (g + 1.0)           # (P, npts)
    ws = 0.5 * xs[:, None] * w                  # (P, npts)
    d1 = modes.shape(s, 1)                      # (n, P, npts)
    return np.einsum("ikl,jkl,kl->kij", d1, d1, ws)


def foreshortening_points(modes: ModeSet, n_beam: int | None = None) -> MassPoints:
    """Gauss points of the beam plus the tip, for the ``"stiffened"`` kinetic energy.

    ``n_beam`` defaults to 16 + 4 n: the integrals of products of phi and D that the
    equations need are then exact to rounding (they converge at about 8 + 4 n points;
    ``tests/test_stiffened.py`` checks against the ModeSet's own rule).
    """
    p = modes.params
    L = p.length
    nb = 16 + 4 * modes.n if n_beam is None else int(n_beam)
    g, w = gauss_legendre(nb)
    x = np.append(0.5 * L * (g + 1.0), L)
    m = np.append(0.5 * L * w * p.rho_a, p.tip_mass)
    phi = np.ascontiguousarray(modes.shape(x).T)
    D = np.ascontiguousarray(slope_integral(modes, x))
    # symmetric by construction, and exactly so
    D = 0.5 * (D + D.transpose(0, 2, 1))
    return MassPoints(x, m, phi, D)


@dataclass(frozen=True)
class BendingPoints:
    """Quadrature of the quartic bending energy of ``"stiffened"``.

    ``x`` (m), ``c = EI w_k`` (N m^3: Gauss-Legendre weights of the beam times EI),
    ``d1[k] = phi'(x_k)`` and ``d2[k] = phi''(x_k)``, each (n,).  Then
    V_4 = 1/2 sum_k c_k (d2_k.q)^2 (d1_k.q)^2 = 1/2 int EI u''^2 u'^2 dx.
    """

    x: np.ndarray
    c: np.ndarray
    d1: np.ndarray
    d2: np.ndarray

    @property
    def size(self) -> int:
        return self.c.shape[0]


def bending_points(modes: ModeSet, n_beam: int | None = None) -> BendingPoints:
    """Gauss-Legendre points of the beam for V_4 = 1/2 int EI u''^2 u'^2 dx.

    ``n_beam`` defaults to 16 + 4 n, the beam points of :func:`foreshortening_points`: the
    integrand is a product of four entire mode-shape derivatives (as are the products of
    phi and D of the kinetic energy), and the rule is exact to rounding from about 8 + 4 n
    points on (``tests/test_stiffened.py`` checks against the ModeSet's own rule).
    """
    p = modes.params
    L = p.length
    nb = 16 + 4 * modes.n if n_beam is None else int(n_beam)
    g, w = gauss_legendre(nb)
    x = 0.5 * L * (g + 1.0)
    c = 0.5 * L * w * p.bending_stiffness
    d1 = np.ascontiguousarray(modes.shape(x, 1).T)
    d2 = np.ascontiguousarray(modes.shape(x, 2).T)
    return BendingPoints(x, c, d1, d2)


def compressed_bending(bp: BendingPoints, tol: float = 1e-14):
    """V_4 as a sum of r = n(n+1)/2 squared quadratic forms, or None.

    V_4 = 1/2 sum_k c_k (q^T G_k q)^2 with G_k = sym(phi''_k phi'_k^T).  With
    e = (q_i q_j)_{i <= j} and g_k the matching coefficients of G_k (off-diagonal ones
    doubled), q^T G_k q = g_k.e and V_4 = 1/2 e^T Y e, Y = sum c_k g_k g_k^T, a Gram matrix
    (positive semidefinite).  Equilibrated, Y = diag(d) U diag(lambda) U^T diag(d), so
    V_4 = 1/2 sum_j (q^T S_j q)^2 with S_j the symmetric matrix of the coefficients
    sqrt(lambda_j) d * u_j.  The gradient is sum_j 2 (q^T S_j q) S_j q.

    Returns S, shape (r', n, n) with r' <= r (eigenvalues at rounding level, of either
    sign, are dropped), or None when that would not save points or does not reproduce the
    equilibrated Y to ``tol``.
    """
    n = bp.d1.shape[1]
    r = n * (n + 1) // 2
    if r >= bp.size:
        return None
    iu, ju = np.triu_indices(n)
    g = bp.d2[:, iu] * bp.d1[:, ju] + bp.d2[:, ju] * bp.d1[:, iu]   # (Q, r)
    g[:, iu == ju] *= 0.5
    Y = (g * bp.c[:, None]).T @ g
    sc = np.sqrt(np.diag(Y))
    if not np.all(sc > 0):
        return None
    lam, U = np.linalg.eigh(Y / np.outer(sc, sc))
    keep = lam > 1e-15 * lam.max()
    lam, U = lam[keep], U[:, keep]
    v = U * np.sqrt(lam) * sc[:, None]                 # column j: coefficients of S_j
    if np.abs((v @ v.T - Y) / np.outer(sc, sc)).max() > tol:
        return None
    S = np.zeros((lam.size, n, n))
    off = iu != ju
    S[:, iu, ju] = v.T
    S[:, ju[off], iu[off]] = v.T[:, off]
    S[:, iu[off], ju[off]] *= 0.5
    S[:, ju[off], iu[off]] *= 0.5
    return S


def compressed_points(pts: MassPoints, tol: float = 1e-14):
    """An equivalent set of n(n+1)/2 'virtual points' for the compiled kernel, or None.

    The compiled RHS of ``"stiffened"`` takes the parts of M and of the velocity forces
    that are quadratic in (x, phi) from the modal constants (I0, h, C, identity) and needs
    from the points only the two sums sum m_k (D_k ox D_k) and sum m_k (phi_k ox D_k).  Any
    set of points (weights s_j, values D~_j, phi~_j) with the same two sums gives the same
    equations.  With d the upper triangle of D (r = n(n+1)/2 entries),
    Y = sum m d d^T = U diag(lambda) U^T (after equilibration) and B = sum m phi d^T, the
    points d~_j = sqrt|lambda_j| u_j, phi~_j = s_j B u_j / sqrt|lambda_j| with weights
    s_j = sign(lambda_j) reproduce both: Y by construction, B because U is orthogonal.  (Y
    is numerically singular from n = 5 on, its smallest eigenvalues rounding noise of
    either sign, hence the signs; phi~ stays bounded since |B u|^2 <= |lambda| sum m |phi|^2.)
    For n = 2 that is 3 points instead of 25.

    Returns (s, phi~, D~), or None when it would not save points or does not reproduce
    the two sums to ``tol`` relative.
    """
    P = pts.size
    n = pts.phi.shape[1]
    r = n * (n + 1) // 2
    if r >= P:
        return None
    iu, ju = np.triu_indices(n)
    d = pts.D[:, iu, ju]                               # (P, r)
    Y = (d * pts.m[:, None]).T @ d                     # sum m d d^T
    B = (pts.phi * pts.m[:, None]).T @ d               # sum m phi d^T, (n, r)
    sc = np.sqrt(np.diag(Y))
    if not np.all(sc > 0):
        return None
    lam, U = np.linalg.eigh(Y / np.outer(sc, sc))      # equilibrated: unit diagonal
    keep = np.abs(lam) > 1e-300
    lam, U = lam[keep], U[:, keep]
    sgn = np.where(lam > 0, 1.0, -1.0)
    root = np.sqrt(np.abs(lam))
    dt = U * root * sc[:, None]                        # column j: d~_j
    phit = (B / sc) @ U / root * sgn                   # column j: phi~_j
    if (np.abs((dt * sgn) @ dt.T - Y).max() > tol * np.abs(Y).max()
            or np.abs((phit * sgn) @ dt.T - B).max() > tol * np.abs(B).max()):
        return None
    Dv = np.zeros((lam.size, n, n))
    Dv[:, iu, ju] = dt.T
    Dv[:, ju, iu] = dt.T
    return sgn, np.ascontiguousarray(phit.T), Dv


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
    nonlinearity : {"stiffened", "stiffened_second_order", "paper", "linear"}
        Which kinetic- and elastic-energy model to use; see the module docstring.

    Notes
    -----
    State vector ``x = [theta_M, theta_J, q_1..q_n, dtheta_M, dtheta_J, dq_1..dq_n]``.
    Inputs are the motor torque ``tau_M`` (N m, motor side) and an optional external
    torque on the joint ``tau_J`` (N m).

    ``C`` is the coefficient of ``1/2 q^T C q dtheta_J^2`` in the kinetic energy of the
    quadratic models; for ``"stiffened"`` it is that of its second-order expansion
    (M_u - G), which fixes the linearisation about a steady spin.

    The bending energy is :meth:`bending_energy`: ``1/2 q^T Omega^2 q`` for the three
    quadratic models, plus the quartic curvature term ``1/2 int EI u''^2 u'^2`` for
    ``"stiffened"`` (:attr:`bending`).  :meth:`stiffness_matrix` is its constant
    (linear) part and :meth:`potential_forces` the whole gradient of V.
    """

    def __init__(self, params: ArmParameters = TABLE_I, n_modes: int = 2,
                 nonlinearity: str = "stiffened"):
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
        elif nonlinearity in ("stiffened", "stiffened_second_order"):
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

    @property
    def foreshortened(self) -> bool:
        """True for the ``"stiffened"`` model (kinetic energy not quadratic in q)."""
        return self.nonlinearity == "stiffened"

    def with_params(self, **changes) -> ArmModel:
        """The same model (modes, nonlinearity) with some parameters changed."""
        return ArmModel(self.params.replace(**changes), self.n_modes, self.nonlinearity)

    @cached_property
    def points(self) -> MassPoints:
        """The link's mass points (beam Gauss points + tip) of the ``"stiffened"`` model."""
        return foreshortening_points(self.modes)

    @cached_property
    def bending(self) -> BendingPoints:
        """Gauss points of the quartic bending energy of the ``"stiffened"`` model."""
        return bending_points(self.modes)

    @cached_property
    def kernel_bending(self):
        """(pb, pS), V_4 for the compiled kernel, one of the two empty.

        ``pb`` (Q, 2n + 1): the bending points, rows ``[EI w_k, phi''(x_k), phi'(x_k)]``,
        O(Q n) per evaluation; ``pS`` (r, n, n): the squared quadratic forms of
        :func:`compressed_bending`, O(r n^2).  The compressed form is used while
        r n <= Q (n <= 3; 5 to 10 times faster than the points at n = 1, 2), the points
        beyond (faster there in practice).  Both empty unless ``"stiffened"``.
        """
        n = self.n_modes
        pb, pS = np.zeros((0, 2 * n + 1)), np.zeros((0, n, n))
        if not self.foreshortened:
            return pb, pS
        b = self.bending
        S = compressed_bending(b) if n * (n * (n + 1) // 2) <= b.size else None
        if S is not None:
            return pb, np.ascontiguousarray(S)
        return np.ascontiguousarray(np.column_stack([b.c, b.d2, b.d1])), pS

    @cached_property
    def kernel_points(self):
        """(m, phi, D) for the compiled kernel: the compressed set of
        :func:`compressed_points` when it exists and is smaller, else :attr:`points`."""
        c = compressed_points(self.points)
        if c is not None:
            return c
        pts = self.points
        return pts.m.copy(), pts.phi.copy(), pts.D.copy()

    # --- structure ----------------------------------------------------------------
    def _split(self, x):
        x = np.asarray(x)
        n = self.n_modes
        return (x[0], x[1], x[2:2 + n], x[n + 2], x[n + 3], x[n + 4:2 * n + 4])

    @cached_property
    def _constant_link_inertia(self) -> np.ndarray:
        """J_J e1 e1^T + J_p j j^T, j = (1, phi'(L)): the hub and the payload's rotation."""
        p = self.params
        j = np.concatenate([[1.0], self.modes.tip_slope])
        M = p.tip_inertia * np.outer(j, j)
        M[0, 0] += p.joint_inertia
        return M

    def _foreshortening_terms(self, q, dth=None, dq=None):
        """Link block M(q) and velocity forces c = sum_k m_k J_k^T A_v,k of "stiffened".

        Per point k: a = x - q^T D q / 2, b = phi.q, J = [[-b, -(D q)^T], [a, phi^T]];
        A_v = (-dq^T D dq - 2 dth db - dth^2 a, 2 dth da - dth^2 b), da = -(D q).dq,
        db = phi.dq.  c is None without rates.  Works on complex input (complex step).
        """
        pts = self.points
        n = self.n_modes
        P = pts.size
        Dq = pts.D @ q                                   # (P, n)
        a = pts.x - 0.5 * (Dq @ q)
        b = pts.phi @ q
        J = np.empty((P, 2, n + 1), dtype=np.result_type(q, float))
        J[:, 0, 0] = -b
        J[:, 0, 1:] = -Dq
        J[:, 1, 0] = a
        J[:, 1, 1:] = pts.phi
        J = J.reshape(2 * P, n + 1)                      # rows: (k, component)
        mJt = J.T * np.repeat(pts.m, 2)
        M = mJt @ J + self._constant_link_inertia
        M = 0.5 * (M + M.T)                              # exactly symmetric
        if dq is None:
            return M, None
        da = -(Dq @ dq)
        db = pts.phi @ dq
        e = (pts.D @ dq) @ dq
        Av = np.empty((P, 2), dtype=np.result_type(q, dq, dth, float))
        Av[:, 0] = -e - 2.0 * dth * db - dth**2 * a
        Av[:, 1] = 2.0 * dth * da - dth**2 * b
        return M, mJt @ Av.reshape(-1)

    def _curvature_terms(self, q):
        """(V_4, dV_4/dq) of "stiffened": V_4 = 1/2 sum_k c_k kappa_k^2 s_k^2 with
        kappa = phi''.q = u'', s = phi'.q = u' at the bending points; zero for the other
        models.  O(Q n); works on complex input (complex step)."""
        if not self.foreshortened:
            z = np.zeros_like(q, dtype=np.result_type(q, float))
            return z.sum(), z
        b = self.bending
        kap = b.d2 @ q
        sl = b.d1 @ q
        ck = b.c * kap * sl
        return 0.5 * (ck @ (kap * sl)), (ck * sl) @ b.d2 + (ck * kap) @ b.d1

    def bending_energy(self, q) -> float:
        """V_b(q) in J: 1/2 q^T Omega^2 q, plus 1/2 int EI u''^2 u'^2 dx for "stiffened"."""
        q = np.asarray(q)
        V = 0.5 * (self.omega2 @ (q * q)) + self._curvature_terms(q)[0]
        return V if np.iscomplexobj(V) else float(V)

    def bending_force(self, q) -> np.ndarray:
        """dV_b/dq: Omega^2 q, plus the curvature term's gradient for "stiffened"."""
        q = np.asarray(q)
        return self.omega2 * q + self._curvature_terms(q)[1]

    def potential_forces(self, x) -> np.ndarray:
        """dV/d(theta_M, theta_J, q): ``stiffness_matrix() @ x[:n+2]`` plus, for
        "stiffened", the quartic bending term (zero in the other models)."""
        x = np.asarray(x)
        nd = self.n_modes + 2
        f = self.stiffness_matrix().astype(np.result_type(x, float)) @ x[:nd]
        f[2:] += self._curvature_terms(x[2:nd])[1]
        return f

    def _link_mass(self, q) -> np.ndarray:
        """The (n+1)x(n+1) link block of M(q), coordinates (theta_J, q)."""
        n = self.n_modes
        if self.foreshortened:
            return self._foreshortening_terms(q)[0]
        M = np.zeros((n + 1, n + 1), dtype=np.result_type(q, float))
        M[0, 0] = self.I0 + q @ self.C @ q
        M[0, 1:] = M[1:, 0] = self.h
        M[1:, 1:] = np.eye(n)
        return M

    def _link_velocity_forces(self, q, dth, dq) -> np.ndarray:
        """Velocity terms c of the link equations (left side): M ddg + c = Q."""
        if self.foreshortened:
            return self._foreshortening_terms(q, dth, dq)[1]
        c = np.zeros(self.n_modes + 1, dtype=np.result_type(q, dq, float))
        c[0] = 2.0 * dth * (q @ self.C @ dq)
        c[1:] = -dth**2 * (self.C @ q)
        return c

    def mass_matrix(self, x) -> np.ndarray:
        """The (n+2)x(n+2) generalised mass matrix M(q) of coordinates (theta_M, theta_J, q)."""
        _, _, q, *_ = self._split(x)
        n = self.n_modes
        M = np.zeros((n + 2, n + 2), dtype=np.result_type(q, float))
        M[0, 0] = self.params.motor_inertia
        M[1:, 1:] = self._link_mass(q)
        return M

    def velocity_forces(self, x) -> np.ndarray:
        """Coriolis / centrifugal terms c(q, dq) on the left side: M ddq + c + ... = Q."""
        _, _, q, _, dth, dq = self._split(x)
        c = np.zeros(self.n_modes + 2, dtype=np.result_type(q, dq, float))
        c[1:] = self._link_velocity_forces(q, dth, dq)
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
        if self.foreshortened:
            M, c = self._foreshortening_terms(q, dthj, dq)
            f = -c
            f[0] += f_gear + tau_J
            f[1:] -= self.omega2 * q + self._curvature_terms(q)[1] + self.modal_c * dq
            acc = np.linalg.solve(M, f)
            acc_j, acc_q = acc[0], acc[1:]
        else:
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

    def kinetic_energy(self, x) -> float:
        """T in J."""
        _, _, q, dthm, dthj, dq = self._split(x)
        if self.foreshortened:
            v = np.concatenate([[dthj], dq])
            T = 0.5 * (self.params.motor_inertia * dthm**2 + v @ self._link_mass(q) @ v)
        else:
            T = 0.5 * (self.params.motor_inertia * dthm**2
                       + (self.I0 + q @ self.C @ q) * dthj**2 + dq @ dq) + dthj * (self.h @ dq)
        return float(T)

    def energy(self, x) -> float:
        """Total mechanical energy T + V in J, V = 1/2 K delta^2 + :meth:`bending_energy`."""
        p = self.params
        thm, thj, q, dthm, dthj, dq = self._split(x)
        delta = thm / p.gear_ratio - thj
        V = 0.5 * p.gear_stiffness * delta**2 + self.bending_energy(q)
        return float(self.kinetic_energy(x) + V)

    # --- outputs --------------------------------------------------------------------
    def tip_deflection(self, x) -> np.ndarray:
        """u(L, t) in m, for a state or an array of states (last axis = state)."""
        x = np.asarray(x)
        return x[..., 2:2 + self.n_modes] @ self.modes.tip

    def root_strain(self, x) -> np.ndarray:
        """Bending strain at the beam surface at the root, (h/2) u''(0): what gauges read."""
        x = np.asarray(x)
        q = x[..., 2:2 + self.n_modes]
        return 0.5 * self.params.thickness * (q @ self.modes.root_curvature)

    def tip_position(self, x) -> np.ndarray:
        """Tip coordinates (X, Y) in the plane, m, shape (..., 2).

        Both stiffened models draw the tip in by the foreshortening q^T D(L) q / 2.
        """
        x = np.asarray(x)
        q = x[..., 2:2 + self.n_modes]
        th = x[..., 1]
        u = q @ self.modes.tip
        ax = np.full_like(u, self.params.length)
        if self.nonlinearity in ("stiffened", "stiffened_second_order"):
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
        stiffening for both stiffened models: the linearisation of "stiffened" about
        q = 0 is that of its second-order expansion, C = M_u - G).
        """
        M = self.mass_matrix(self.rest_state())
        K = self.stiffness_matrix()
        K[2:, 2:] -= hub_speed**2 * self.C
        if motor_locked:
            M, K = M[1:, 1:], K[1:, 1:]
        w2 = scipy.linalg.eigh(K, M, eigvals_only=True)
        if not motor_locked:
            # the rigid-body mode is the eigenvalue nearest zero, not the smallest: above
            # the paper model's softening limit a flexible mode goes negative (unstable)
            w2 = np.delete(w2, np.argmin(np.abs(w2)))
        w2 = np.sort(w2)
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
