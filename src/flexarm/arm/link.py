r"""The link (hub + beam + payload) as a mechanical model: its kinetic and bending energy.

The arm's link coordinates are :math:`g = (\theta_J, q)`; a link model gives the link
block :math:`M(q)` of the mass matrix, its velocity (Coriolis and centrifugal) forces, the
bending energy :math:`V_b(q)` and its gradient, and solves :math:`M(q)\ddot g = f` for the
accelerations.  Each ``[model] nonlinearity`` option is one link model;
:class:`flexarm.arm.model.ArmModel` adds the motor and the harmonic drive to it.

The link mass matrix :math:`M(q)` and the bending energy :math:`V_b` depend on the
``nonlinearity`` option (``docs/elastica.md`` and ``docs/stiffening.md`` have the
derivations):

* ``"elastica"`` (the default): the beam written in the angle of its tangent,
  :math:`\alpha(s) = \sum_i q_i\phi_i'(s)`, arc length s, so that its kinematics
  :math:`p(s) = \int_0^s(\cos\alpha, \sin\alpha)`, its curvature :math:`\alpha'` and its
  inextensibility are exact.  The bending energy
  :math:`V_b = \tfrac12\int EI\alpha'^2 = \tfrac12 q^T\Omega^2 q` is then exact *and*
  quadratic, and all the geometric nonlinearity is in the mass matrix:

  .. math::

      M(q) = J_J e_1e_1^T + J_p jj^T + \iint W(s, s')\cos(\alpha(s) - \alpha(s'))\,
             \tilde\phi(s)\tilde\phi(s')^T ds\,ds', \qquad
      c = \iint W\sin(\alpha(s) - \alpha(s'))\,\omega(s')^2\,\tilde\phi(s)\,ds\,ds',

  with :math:`\tilde\phi = (1, \phi')`, :math:`\omega = \tilde\phi^T\dot g` the
  absolute rate of turn of the tangent and :math:`W(s, s')` the mass outboard of
  :math:`\max(s, s')`, payload included (:class:`ElasticaLink`);
* ``"stiffened"``: the geometrically consistent foreshortening model.  A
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

from functools import cached_property

import numpy as np

from ..errors import ConfigError
from .modes import ModeSet
from .parameters import ArmParameters
from .quadrature import (
    BendingPoints,
    ElasticaQuadrature,
    MassPoints,
    bending_points,
    compressed_bending,
    compressed_points,
    elastica_quadrature,
    foreshortening_points,
    slope_integral,
)

__all__ = ["NONLINEARITIES", "Link", "QuadraticLink", "ForeshortenedLink", "ElasticaLink",
           "make_link"]

#: the plant models (kinetic and bending energy), the default first
NONLINEARITIES = ("elastica", "stiffened", "stiffened_second_order", "paper", "linear")


class Link:
    """What every link model shares: the modal constants of the clamped-mass modes.

    ``I0`` (rigid hub + beam + payload inertia), ``h`` (hub-mode coupling), ``omega``,
    ``omega2``, the modal damping ``modal_c = 2 zeta omega``, and ``C``, the coefficient of
    ``1/2 q^T C q dtheta_J^2`` in the kinetic energy (of its second-order expansion for
    ``"stiffened"`` and ``"elastica"``: M_u - G, which fixes the linearisation about a
    steady spin).

    Each link also brings its own kinematics, what :mod:`flexarm.arm.outputs` reads off a
    state: :meth:`tip_transverse`, :meth:`tip_axial`, :meth:`tip_slope`,
    :meth:`beam_points` and :meth:`tip_normal_acceleration`.  Those of this class are the
    displacement field's, :math:`p(x) = (x + s(x), u(x))` in the hub frame with
    :math:`u = \\phi(x)^Tq` and, when ``draws_in``, the second-order foreshortening of the
    inextensible beam :math:`s(x) = -\tfrac12 q^TD(x)q`, :math:`D(x) = \\int_0^x
    \\phi'\\phi'^T`, else :math:`s = 0`.
    """

    #: True when the kinetic energy is not quadratic in q (the compiled "exact" kernel)
    #: the plant kind of the compiled right-hand side (``flexarm.arm.kernel.KIND_*``)
    kernel_kind = 0

    def __init__(self, modes: ModeSet, params: ArmParameters, C: np.ndarray,
                 draws_in: bool = False):
        self.modes = modes
        #: whether the beam's points are drawn in by the foreshortening (both stiffened
        #: models) or keep their axial place x (``"paper"``, ``"linear"``)
        self.draws_in = bool(draws_in)
        self.params = params
        self.zeta = np.array(params.damping_ratios(modes.n))
        self.I0 = params.hub_inertia_rigid
        self.h = modes.coupling.copy()
        self.omega = modes.omega.copy()
        self.omega2 = self.omega**2
        self.C = C
        self.modal_c = 2.0 * self.zeta * self.omega

    @property
    def n(self) -> int:
        return self.modes.n

    @cached_property
    def points(self) -> MassPoints:
        """The beam's mass points (Gauss points + tip) of the foreshortening model."""
        return foreshortening_points(self.modes)

    @cached_property
    def bending(self) -> BendingPoints:
        """Gauss points of the quartic bending energy of the ``"stiffened"`` model."""
        return bending_points(self.modes)

    @cached_property
    def kernel_points(self):
        """(m, phi, D) for the compiled kernel: the compressed set of
        :func:`compressed_points` when it exists and is smaller, else :attr:`points`."""
        c = compressed_points(self.points)
        if c is not None:
            return c
        pts = self.points
        return pts.m.copy(), pts.phi.copy(), pts.D.copy()

    @property
    def kernel_bending(self):
        """(pb, pS): the quartic bending energy for the compiled kernel (both empty here)."""
        n = self.n
        return np.zeros((0, 2 * n + 1)), np.zeros((0, n, n))

    def curvature_terms(self, q):
        """(V_4, dV_4/dq), the bending energy beyond 1/2 q^T Omega^2 q: zero here."""
        z = np.zeros_like(q, dtype=np.result_type(q, float))
        return z.sum(), z

    def bending_energy(self, q):
        """V_b(q) in J: 1/2 q^T Omega^2 q + V_4(q)."""
        q = np.asarray(q)
        V = 0.5 * (self.omega2 @ (q * q)) + self.curvature_terms(q)[0]
        return V if np.iscomplexobj(V) else float(V)

    def bending_force(self, q) -> np.ndarray:
        """dV_b/dq."""
        q = np.asarray(q)
        return self.omega2 * q + self.curvature_terms(q)[1]

    # --- kinematics: what the outputs read (q may carry leading axes) -----------------
    def tip_transverse(self, q):
        """The tip's transverse coordinate in the hub frame, u(L) = phi(L).q (m)."""
        return np.asarray(q) @ self.modes.tip

    def tip_axial(self, q):
        """The tip's axial coordinate in the hub frame, L - q^T D(L) q / 2 when drawn in,
        else L (m)."""
        q = np.asarray(q)
        L = self.params.length
        if not self.draws_in:
            return np.full(q.shape[:-1], L, dtype=np.result_type(q, float))
        return L - 0.5 * np.einsum("...i,ij,...j->...", q, self.modes.slope_gram, q)

    def tip_slope(self, q):
        """Angle of the beam's tangent at the tip in the hub frame (rad): the direction of
        (a', b') = (1 - u'^2/2, u') when drawn in, else (1, u'), u' = phi'(L).q."""
        s = np.asarray(q) @ self.modes.tip_slope
        return np.arctan(s / (1.0 - 0.5 * s * s)) if self.draws_in else np.arctan(s)

    def beam_points(self, q, xs):
        """(axial, transverse) hub-frame coordinates of the beam at stations xs (m), each
        of shape (..., len(xs)): (x_s + s(x_s), u(x_s))."""
        q = np.asarray(q)
        xs = np.atleast_1d(np.asarray(xs, dtype=float))
        u = q @ self.modes.shape(xs)
        ax = np.broadcast_to(xs, u.shape)
        if self.draws_in:
            ax = ax - 0.5 * np.einsum("...i,pij,...j->...p", q, slope_integral(self.modes, xs),
                                      q)
        return ax, u

    def tip_normal_acceleration(self, q, dth, dq, ddth, ddq):
        r"""Inertial acceleration of the tip along the beam's normal there (m/s^2), from the
        state and its accelerations (one state; complex input allowed).

        In the hub frame, turning at :math:`\dot\theta`, the tip's inertial acceleration is
        :math:`\ddot p + 2\dot\theta\,J\dot p + \ddot\theta\,Jp - \dot\theta^2 p`
        (:math:`J` the rotation by +90 deg): the elastic, Coriolis, rigid tangential and
        centripetal parts, projected on the unit normal :math:`(-b', a')/|(a', b')|` of the
        tip's tangent.  At rest it is :math:`L\ddot\theta_J + \ddot u(L)`.
        """
        tip, slope = self.modes.tip, self.modes.tip_slope
        b, db, ddb = q @ tip, dq @ tip, ddq @ tip
        s = q @ slope                                   # u'(L)
        if self.draws_in:
            D = self.modes.slope_gram
            a = self.params.length - 0.5 * (q @ D @ q)
            da = -(q @ D @ dq)
            dda = -(dq @ D @ dq + q @ D @ ddq)
            ta = 1.0 - 0.5 * s * s
        else:
            a = self.params.length
            da = dda = 0.0 * b
            ta = 1.0 + 0.0 * s
        ax = dda - 2.0 * dth * db - ddth * b - dth * dth * a
        ay = ddb + 2.0 * dth * da + ddth * a - dth * dth * b
        return (-s * ax + ta * ay) / np.sqrt(ta * ta + s * s)


class QuadraticLink(Link):
    """``"stiffened_second_order"``, ``"paper"`` and ``"linear"``: kinetic energy quadratic in
    (q, dq), ``M = [[I0 + q^T C q, h^T], [h, I]]``, small-slope bending energy.

    The link block is solved in O(n) through its Schur complement ``m11 - h^T h``.
    """

    def mass(self, q) -> np.ndarray:
        """The (n+1)x(n+1) link block of M(q), coordinates (theta_J, q)."""
        n = self.n
        M = np.zeros((n + 1, n + 1), dtype=np.result_type(q, float))
        M[0, 0] = self.I0 + q @ self.C @ q
        M[0, 1:] = M[1:, 0] = self.h
        M[1:, 1:] = np.eye(n)
        return M

    def velocity_forces(self, q, dth, dq) -> np.ndarray:
        """Velocity terms c of the link equations (left side): M ddg + c = Q."""
        c = np.zeros(self.n + 1, dtype=np.result_type(q, dq, float))
        c[0] = 2.0 * dth * (q @ self.C @ dq)
        c[1:] = -dth**2 * (self.C @ q)
        return c

    def kinetic_energy(self, q, dth, dq):
        """The link's kinetic energy (hub, beam, payload) in J."""
        return 0.5 * ((self.I0 + q @ self.C @ q) * dth**2 + dq @ dq) + dth * (self.h @ dq)

    def accelerations(self, q, dth, dq, f_hub):
        """(ddtheta_J, ddq) under the hub torque ``f_hub`` (gear spring + external)."""
        Cq = self.C @ q
        m11 = self.I0 + q @ Cq
        f1 = f_hub - 2.0 * dth * (Cq @ dq)
        f2 = dth**2 * Cq - self.omega2 * q - self.modal_c * dq
        acc_j = (f1 - self.h @ f2) / (m11 - self.h @ self.h)
        return acc_j, f2 - self.h * acc_j


class _ConfigurationLink(Link):
    """A link whose mass matrix depends on q: M(q) and the velocity terms c both come
    from one ``terms(q, dth, dq)`` (the subclass's kinematics), and the dynamics from
    them.  The bending energy beyond the modal one enters through ``curvature_terms``
    (zero unless the subclass has it)."""

    def mass(self, q) -> np.ndarray:
        """The (n+1)x(n+1) link block of M(q), coordinates (theta_J, q)."""
        return self.terms(q)[0]

    def velocity_forces(self, q, dth, dq) -> np.ndarray:
        """Velocity terms c of the link equations (left side): M ddg + c = Q."""
        return self.terms(q, dth, dq)[1]

    def kinetic_energy(self, q, dth, dq):
        """The link's kinetic energy (hub, beam, payload) in J."""
        v = np.concatenate([[dth], dq])
        return 0.5 * (v @ self.mass(q) @ v)

    def accelerations(self, q, dth, dq, f_hub):
        """(ddtheta_J, ddq) under the hub torque ``f_hub`` (gear spring + external)."""
        M, c = self.terms(q, dth, dq)
        f = -c
        f[0] += f_hub
        f[1:] -= self.omega2 * q + self.curvature_terms(q)[1] + self.modal_c * dq
        acc = np.linalg.solve(M, f)
        return acc[0], acc[1:]


class ForeshortenedLink(_ConfigurationLink):
    """``"stiffened"``: exact kinetic energy of the foreshortening kinematics and the
    bending energy of the exact curvature to fourth order (module docstring)."""

    kernel_kind = 1

    def __init__(self, modes: ModeSet, params: ArmParameters, C: np.ndarray,
                 draws_in: bool = True):
        super().__init__(modes, params, C, draws_in)

    @cached_property
    def kernel_bending(self):
        """(pb, pS), V_4 for the compiled kernel, one of the two empty.

        ``pb`` (Q, 2n + 1): the bending points, rows ``[EI w_k, phi''(x_k), phi'(x_k)]``,
        O(Q n) per evaluation; ``pS`` (r, n, n): the squared quadratic forms of
        :func:`compressed_bending`, O(r n^2).  The compressed form is used while
        r n <= Q (n <= 3; 5 to 10 times faster than the points at n = 1, 2), the points
        beyond (faster there in practice).
        """
        n = self.n
        pb, pS = np.zeros((0, 2 * n + 1)), np.zeros((0, n, n))
        b = self.bending
        S = compressed_bending(b) if n * (n * (n + 1) // 2) <= b.size else None
        if S is not None:
            return pb, np.ascontiguousarray(S)
        return np.ascontiguousarray(np.column_stack([b.c, b.d2, b.d1])), pS

    @cached_property
    def _constant_inertia(self) -> np.ndarray:
        """J_J e1 e1^T + J_p j j^T, j = (1, phi'(L)): the hub and the payload's rotation."""
        p = self.params
        j = np.concatenate([[1.0], self.modes.tip_slope])
        M = p.tip_inertia * np.outer(j, j)
        M[0, 0] += p.joint_inertia
        return M

    def terms(self, q, dth=None, dq=None):
        """Link block M(q) and velocity forces c = sum_k m_k J_k^T A_v,k of "stiffened".

        Per point k: a = x - q^T D q / 2, b = phi.q, J = [[-b, -(D q)^T], [a, phi^T]];
        A_v = (-dq^T D dq - 2 dth db - dth^2 a, 2 dth da - dth^2 b), da = -(D q).dq,
        db = phi.dq.  c is None without rates.  Works on complex input (complex step).
        """
        pts = self.points
        n = self.n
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
        M = mJt @ J + self._constant_inertia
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

    def curvature_terms(self, q):
        """(V_4, dV_4/dq): V_4 = 1/2 sum_k c_k kappa_k^2 s_k^2 with kappa = phi''.q = u'',
        s = phi'.q = u' at the bending points.  O(Q n); works on complex input."""
        b = self.bending
        kap = b.d2 @ q
        sl = b.d1 @ q
        ck = b.c * kap * sl
        return 0.5 * (ck @ (kap * sl)), (ck * sl) @ b.d2 + (ck * kap) @ b.d1


class ElasticaLink(_ConfigurationLink):
    r"""``"elastica"``: the beam in the angle of its tangent, exact kinematics, exact and
    quadratic bending energy (module docstring; ``docs/elastica.md`` has the derivation).

    The tangent angle relative to the hub is :math:`\alpha(s) = \sum_i q_i\phi_i'(s)`
    at arc length s, in the slopes of the same clamped-mass modes, so for small q the
    transverse displacement is :math:`\phi(s)^Tq` and the coordinates mean what they mean
    in the other options.  On the nodes of :attr:`quadrature` (nq Gauss points, spectral
    integration matrix S, mass kernel :math:`\mathcal W`), with :math:`c_j, s_j` the
    cosine and sine of the tangent angle at node j, :math:`X_c = \mathrm{diag}(c)P`,
    :math:`X_s = \mathrm{diag}(s)P` (P the rows :math:`(1, \phi'(s_j))`) and
    :math:`\omega = P\dot g` the rate of turn of the tangents,

    .. math::

        M = \Delta M + X_c^T\mathcal W X_c + X_s^T\mathcal W X_s, \qquad
        c = (\mathcal W X_s)^T(c\circ\omega^2) - (\mathcal W X_c)^T(s\circ\omega^2),

    :math:`\Delta M = M_{lin} - P^T\mathcal W P` the constant correction that makes
    :math:`M(0) = M_{lin} = [[I_0, h^T], [h, I]]` exactly for any nq: the linearisation
    about rest is the ``"linear"`` model's by construction, and the quadrature carries only
    the geometric part, of order :math:`q^2`.  :math:`M(q)` is a Gram matrix of the
    velocity field, positive definite for every q.  O(nq^2 n) per evaluation.

    ``nq`` overrides the node rule :func:`flexarm.arm.quadrature.elastica_nodes` (tests).
    """

    kernel_kind = 2

    def __init__(self, modes: ModeSet, params: ArmParameters, C: np.ndarray,
                 nq: int | None = None):
        super().__init__(modes, params, C, draws_in=False)
        self._nq = nq

    @cached_property
    def quadrature(self) -> ElasticaQuadrature:
        """Nodes, weights, mass kernel and constant correction of the link."""
        return elastica_quadrature(self.modes, self._nq)

    def terms(self, q, dth=None, dq=None):
        """(M(q), c(q, dg)) of the link, c None without rates.  Works on complex input."""
        Q = self.quadrature
        al = Q.slopes @ q
        co, si = np.cos(al), np.sin(al)
        Xc = co[:, None] * Q.P
        Xs = si[:, None] * Q.P
        Yc = Q.W @ Xc
        Ys = Q.W @ Xs
        M = Xc.T @ Yc + Xs.T @ Ys + Q.dM
        M = 0.5 * (M + M.T)                              # exactly symmetric
        if dq is None:
            return M, None
        om = Q.P[:, 0] * dth + Q.slopes @ dq            # rate of turn at the nodes
        om2 = om * om
        return M, Ys.T @ (co * om2) - Yc.T @ (si * om2)


    def spin_matrix(self) -> np.ndarray:
        r"""The coefficient C of :math:`M_{11}(q) = I_0 + q^TCq + O(q^4)` from the
        quadrature: with :math:`\cos a = 1 - a^2/2 + \ldots`, :math:`\sin a = a + \ldots`,
        :math:`C = \Phi'^T\mathcal W\Phi' - \Phi'^T\mathrm{diag}(\mathcal W 1)\Phi'`
        (:math:`\Phi'` the slopes at the nodes).  It equals :attr:`C` = M_u - G, the
        geometric stiffness of Southwell, which the tests check: the linearisation about
        a steady spin is that of the stiffened models."""
        Q = self.quadrature
        D = Q.slopes
        C = D.T @ Q.W @ D - (D.T * (Q.W @ np.ones(Q.size))) @ D
        return 0.5 * (C + C.T)

    # --- kinematics: the exact ones of the tangent-angle field -------------------------
    def _alpha(self, q):
        return np.asarray(q) @ self.quadrature.slopes.T

    def tip_transverse(self, q):
        """int_0^L sin(alpha) ds (m), written phi(L).q + int (sin alpha - alpha) so that
        its linear part is exactly the modes' phi(L).q."""
        al = self._alpha(q)
        return np.asarray(q) @ self.modes.tip + (np.sin(al) - al) @ self.quadrature.w

    def tip_axial(self, q):
        """int_0^L cos(alpha) ds = L + int (cos alpha - 1) (m)."""
        return self.params.length + (np.cos(self._alpha(q)) - 1.0) @ self.quadrature.w

    def tip_slope(self, q):
        """alpha(L) = phi'(L).q (rad), exactly."""
        return np.asarray(q) @ self.modes.tip_slope

    def beam_points(self, q, xs):
        """(axial, transverse) hub-frame coordinates of the beam at arc lengths xs (m),
        each (..., len(xs)): the integrals of (cos alpha, sin alpha) over [0, x_s], by the
        link's node rule scaled to [0, x_s] (at x_s = L, the very nodes of the tip)."""
        q = np.asarray(q)
        xs = np.atleast_1d(np.asarray(xs, dtype=float))
        Q = self.quadrature
        r = xs[:, None] / self.params.length               # (P, 1)
        nodes, w = r * Q.s, r * Q.w                        # (P, nq)
        al = np.einsum("...i,ipj->...pj", q, self.modes.shape(nodes, 1))
        ax = xs + np.einsum("...pj,pj->...p", np.cos(al) - 1.0, w)
        u = q @ self.modes.shape(xs) + np.einsum("...pj,pj->...p", np.sin(al) - al, w)
        return ax, u

    def tip_normal_acceleration(self, q, dth, dq, ddth, ddq):
        r"""Inertial acceleration of the tip along the beam's normal there (m/s^2): with
        :math:`\dot\omega = \ddot\theta_J + \phi'^T\ddot q` and
        :math:`d = \alpha - \alpha(L)`,

        .. math::

            a_n = \int_0^L [\dot\omega\cos d - \omega^2\sin d]\,ds
                = L\ddot\theta_J + \phi(L)^T\ddot q
                  + \int_0^L [\dot\omega(\cos d - 1) - \omega^2\sin d]\,ds

        (the inertial acceleration :math:`e^{i\theta}\int(i\dot\omega - \omega^2)
        e^{i\alpha}` of the tip projected on its normal :math:`ie^{i(\theta + \alpha_L)}`),
        its linear part exact.  One state; complex input allowed."""
        Q = self.quadrature
        d = Q.slopes @ q - self.tip_slope(q)
        om = dth + Q.slopes @ dq
        dom = ddth + Q.slopes @ ddq
        lin = self.params.length * ddth + self.modes.tip @ ddq
        return lin + (dom * (np.cos(d) - 1.0) - om * om * np.sin(d)) @ Q.w


def make_link(nonlinearity: str, modes: ModeSet, params: ArmParameters) -> Link:
    """The link model of a ``[model] nonlinearity`` option."""
    if nonlinearity not in NONLINEARITIES:
        raise ConfigError(f"model.nonlinearity = {nonlinearity!r} is not allowed; "
                          f"choose one of {', '.join(NONLINEARITIES)}")
    if nonlinearity == "paper":
        C = modes.displacement_gram.copy()
    elif nonlinearity in ("elastica", "stiffened", "stiffened_second_order"):
        # the exact kinematics linearised about a steady spin: Southwell's geometric
        # stiffness, for the elastica too (ElasticaLink.spin_matrix)
        C = modes.displacement_gram - modes.geometric_stiffness
    else:
        C = np.zeros((modes.n, modes.n))
    if nonlinearity == "elastica":
        return ElasticaLink(modes, params, C)
    if nonlinearity == "stiffened":
        return ForeshortenedLink(modes, params, C)
    return QuadraticLink(modes, params, C, draws_in=nonlinearity == "stiffened_second_order")
