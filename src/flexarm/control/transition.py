r"""Planned transitions of the hub path: the minimum-jerk hub motion that puts every
design model's beam on its target.

On a transition :math:`[t_a, t_b]` the hub path is

.. math::

    \theta(t) = b(t) + \theta_c(t), \qquad \ddot\theta_c = a_c = \sum_j s_j B_j(t),

with :math:`b` the degree-9 Hermite polynomial that matches position and four derivatives
of the paths on either side (C^4: the motor torque contains :math:`\theta^{(4)}` through
the gear twist), and :math:`a_c` a degree-7 B-spline on uniform knots whose first and last
five coefficients are zero, so that :math:`a_c` and its first four derivatives vanish at
both ends; :math:`\theta_c(t_a) = \dot\theta_c(t_a) = 0` by construction and
:math:`\theta_c(t_b) = \dot\theta_c(t_b) = 0` are two linear constraints
(:math:`\int a_c = \int (t_b - t) a_c = 0`).  The correction leaves every end jet alone.

**The rule.**  Of all such paths, the one that puts the beam of each of the k design
models (payloads) on its target at :math:`t_b` (rest, or its own periodic orbit) with the
least :math:`\int_{t_a}^{t_b}\dddot\theta^2\,dt`: the minimum-jerk path (the classic
smoothness criterion of planned arm motion), its end conditions those of the
controller's model linearised at rest, per design model,

.. math::

    \ddot q + 2Z\Omega\dot q + \Omega^2 q = -h\,\ddot\theta , \qquad (q, \dot q)(t_b)
    \text{ given.}

Two other objectives were tried and measured (``docs/rig.md``, rule 3).  The least
motor-torque energy of the flexible arm, :math:`\int\tau_M^2`, is blind to hub motion at
the arm's free frequencies (with the gear rigid, :math:`N\tau_M = (M_s - h^T h)
\ddot\theta - h^T(\Omega^2 q + 2Z\Omega\dot q)` vanishes there for any hub motion), and
planned hub jerks of 1.5e4 rad/s^3 on the paper's sine start.  The least hub
acceleration, :math:`\int\ddot\theta^2`, left a boundary layer where the correction must
vanish with four derivatives: 7.6e3 rad/s^3 there, and an off-nominal beam (0.15 kg) 111
mm off its orbit at the join, against 496 rad/s^3 and 14 mm for the minimum-jerk start
(the modal planner before this one: 496 and 22 mm).

Everything is linear in the spline coefficients s, so on the linear beams the rule is an
equality-constrained least-squares problem, solved once (KKT).  Its solution is affine in
the end-state changes the constraints ask for: :math:`s(c) = s_0 + D c`, where c holds,
per design model and mode, the change of :math:`(\omega_i q_i, \dot q_i)` at
:math:`t_b` (the square root of twice the modal energy of the mismatch).  The plan's
unknowns are those 2 n k numbers.  On the linear beams the residual is exactly
:math:`r_0 + c`; on the nonlinear models (centrifugal stiffening, the elastica's
geometry) Levenberg-Marquardt corrects c, with that identity as its first Jacobian, each
step one beam integration per design model
(:class:`~flexarm.control.feedforward.HubDrivenBeam`).

Why this family and not a square one: leaving k close frequencies at rest asks the hub's
acceleration to have no content at any of them, which takes the whole transition.  The
earlier planner (2 n k modal terms under a (1 - u^2)^5 bubble, a square system) needed
13 N m for a 1 rad move in 1 s on a 0.9 m arm, and its Newton diverged there; least
squares over a spline of some hundred knots spreads the motion over the whole move.
:mod:`flexarm.control.move_bound` gives the least peak torque any path needs.

A move is refused, with the shortest that can be planned, where its path would swing the
hub faster than :data:`SPEED_FRACTION` of the first hub-held beam frequency (centrifugal
stiffening) or need more torque than the feedforward may use (:func:`rest_to_rest`).

Knots: spacing min(pi / (2 omega_max), T / (4 (2 n k + 2))), omega_max the fastest
hub-held beam frequency of the design models, so that the spline can carry content at
every mode it must cancel (a degree-7 B-spline's spectrum is sinc^8(omega h / 2): 0.43 at
that spacing).  The linear beams are propagated exactly (first-order hold) on a grid of a
quarter of a knot interval, at most 0.2 / omega_max.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import numpy.polynomial.legendre as leg
import scipy.linalg
from scipy.interpolate import BSpline

from ..errors import ConfigError, DesignError
from . import feedforward as ff
from .move_bound import least_peak_speed, least_peak_torque, shortest_move, shortest_move_at_speed

__all__ = ["SplineTransition", "TransitionPlan", "plan_transition", "rest_to_rest",
           "start_from_rest", "chebyshev_payloads", "PLAN_TOLERANCE", "linear_transition",
           "shortest_planned_move", "plan_moves", "suppress_vibration", "SPEED_FRACTION"]

#: largest tip amplitude (m) a plan may leave in a design model: 1 um, 1/20 of the
#: tightest vibration requirement of the rig's tasks (0.02 mm)
PLAN_TOLERANCE = 1e-6
#: the spline's degree: a_c is C^6, so the torque (which holds theta^(4) = a_c'') is C^4
#: inside the transition and a cubic spline through it interpolates to O(h^4)
DEGREE = 7
#: boundary coefficients set to zero at each end: a_c and its first four derivatives vanish
#: there, so the correction leaves the Hermite base's C^4 end jets alone
N_ZERO = ff.JET_ORDER + 1
#: tip change (m) of one forward-difference step of the plan's coefficients: well above the
#: beam integration's error (~1e-12 m), well inside its linear range (measured: with 1e-6
#: the 0.4 kg arm's 1 rad move in 1.09 s stalled 3 um from rest, with 1e-8 it converges)
FD_TIP = 1e-8
#: a move's planned hub speed, at most this fraction of the nominal model's first
#: hub-held beam frequency: centrifugal stiffening then shifts that mode's stiffness by
#: at most (1/3)^2 = 11 %, where the plan's search (linearised at rest) converges with a
#: margin (measured: on Table I up to 0.55 and not at 0.75; the 0.4 kg arm takes all 40
#: steps at 0.25)
SPEED_FRACTION = 1.0 / 3.0


class SplineTransition:
    """theta(t) = base(t) + theta_c(t) on [t0, t0 + T] (module docstring).

    ``base``: the Legendre coefficients of the Hermite base (a transition between two
    paths), or a hub path (a given path whose vibration the correction suppresses);
    ``knots``: the degree-7 spline's knot vector; ``s0``, ``D``: the spline coefficients are
    ``s0 + D c`` (zero on the five boundary functions at each end); ``c``: the plan's
    coefficients, the linear beams' end-state changes.
    """

    breaks = ()
    period = None

    def __init__(self, t0, T, base, knots, s0, D, c=None):
        self.t0, self.T = float(t0), float(T)
        self.base = base if hasattr(base, "jet") else ff.PolyPiece(t0, T, base)
        self.knots = np.asarray(knots, float)
        self.s0 = np.asarray(s0, float)
        self.D = np.asarray(D, float)
        self.c = np.zeros(self.D.shape[1]) if c is None else np.asarray(c, float)
        self._set()

    def _set(self):
        acc = BSpline(self.knots, self.s0 + self.D @ self.c, DEGREE, extrapolate=False)
        self._ders = [acc.antiderivative(2), acc.antiderivative(1), acc]
        # derivatives to the order HoldCompensated asks of a JET_ORDER jet
        for _ in range(ff.JET_ORDER):
            self._ders.append(self._ders[-1].derivative())

    def with_coefficients(self, c):
        new = object.__new__(SplineTransition)
        new.__dict__.update(self.__dict__)
        new.c = np.asarray(c, float)
        new._set()
        return new

    def jet(self, t, order=ff.JET_ORDER):
        t = np.atleast_1d(np.asarray(t, float))
        # the spline is defined on [t0, t0 + T]; the piece is only asked there (to rounding)
        tc = np.clip(t, self.t0, self.t0 + self.T)
        corr = np.array([self._ders[k](tc) for k in range(order + 1)])
        return self.base.jet(t, order) + corr

    def unit_jets(self, t, order=2):
        """(coefficients, order + 1, len(t)): the jet's change per unit of each coefficient
        (the columns of D as one spline with many coefficient columns)."""
        tc = np.clip(np.atleast_1d(np.asarray(t, float)), self.t0, self.t0 + self.T)
        acc = BSpline(self.knots, self.D, DEGREE, extrapolate=False)
        ders = [acc.antiderivative(2), acc.antiderivative(1), acc]
        while len(ders) < order + 1:
            ders.append(ders[-1].derivative())
        return np.array([ders[k](tc) for k in range(order + 1)]).transpose(2, 0, 1)

    def describe(self):
        return (f"transition on [{self.t0:g}, {self.t0 + self.T:g}] s "
                f"({self.D.shape[1]} planned coefficients)")


@dataclass
class TransitionPlan:
    """A planned hub path and what it leaves in each design model."""

    path: ff.PiecewisePath
    t_start: float
    t_end: float
    coefficients: np.ndarray
    models: list
    residual_tip: list          # tip amplitude of each design model's end mismatch, m
    iterations: int
    seconds: float
    orbits: list = field(default_factory=list)
    #: the coefficients' directions of unit jerk: columns of c per unit
    #: |int theta'''^2 dt|^(1/2) change, cheapest first (an orthonormal basis of the
    #: correction space in the jerk metric; the per-payload, per-mode coefficients are
    #: ill-conditioned where the payloads' frequencies nearly coincide, their second
    #: modes above all), and the plan's own jerk norm
    jerk_directions: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    jerk_norm: float = 0.0
    #: a given path's plan: the largest change the correction makes to it (rad)
    path_deviation: float = 0.0


def chebyshev_payloads(lo, hi, k):
    """k Chebyshev nodes (first kind) of [lo, hi], ascending.

    The beam's end state is a smooth function of the payload; vanishing at k nodes leaves
    an interpolation error proportional to prod (m - m_i), smallest over the range at the
    Chebyshev nodes."""
    i = np.arange(k)
    return np.sort(0.5 * (lo + hi) + 0.5 * (hi - lo) * np.cos((2 * i + 1) * np.pi / (2 * k)))


def _check_models(models):
    models = list(models)
    if not models:
        raise ConfigError("feedforward.models is empty: give at least one design model")
    if any(m.n_modes != models[0].n_modes for m in models):
        raise ConfigError("feedforward.models must all have the same model.n_modes")
    return models


def _hermite_legendre(ja, jb, T, order=ff.JET_ORDER):
    """Legendre coefficients (u in [-1, 1] over T) of the degree 2 order + 1 polynomial
    with derivatives 0..order ``ja`` at the start and ``jb`` at the end."""
    deg = 2 * order + 1
    A = np.zeros((deg + 1, deg + 1))
    g = 2.0 / T
    for j in range(deg + 1):
        e = np.zeros(deg + 1)
        e[j] = 1.0
        for k in range(order + 1):
            dk = leg.legder(e, k) if k else e
            A[k, j] = leg.legval(-1.0, dk) * g**k
            A[order + 1 + k, j] = leg.legval(1.0, dk) * g**k
    return np.linalg.solve(A, np.concatenate([ja[:order + 1], jb[:order + 1]]))


def _modal_blocks(model):
    """(A, B) of the hub-held linear beam x = (q, dq), input the hub acceleration."""
    n = model.n_modes
    w = np.asarray(model.modes.omega, float)
    zeta = np.asarray(model.modal_c, float) / (2.0 * w)
    A = np.zeros((2 * n, 2 * n))
    A[:n, n:] = np.eye(n)
    A[n:, :n] = -np.diag(w**2)
    A[n:, n:] = -np.diag(2.0 * zeta * w)
    B = np.zeros(2 * n)
    B[n:] = -np.asarray(model.modes.coupling, float)
    return A, B


def _foh(A, B, h):
    """(Phi, G0, G1): x+ = Phi x + G0 a_k + G1 a_k+1, exact for a linear in a step."""
    n = A.shape[0]
    M = np.zeros((n + 2, n + 2))
    M[:n, :n] = A * h
    M[:n, n] = B * h
    M[n, n + 1] = 1.0
    E = scipy.linalg.expm(M)
    return E[:n, :n], E[:n, n] - E[:n, n + 1], E[:n, n + 1]


def _propagate(model, acc, h, history=True):
    """States (G, 2n, m) of the hub-held linear beam under each column of ``acc`` (G, m),
    sampled on a uniform grid of step h, from rest; without ``history`` only the last,
    (2n, m)."""
    A, B = _modal_blocks(model)
    Phi, G0, G1 = _foh(A, B, h)
    G, m = acc.shape
    X = np.zeros((G, A.shape[0], m)) if history else None
    x = np.zeros((A.shape[0], m))
    for k in range(G - 1):
        x = Phi @ x + np.outer(G0, acc[k]) + np.outer(G1, acc[k + 1])
        if history:
            X[k + 1] = x
    return X if history else x


def _torque(model, acc, X):
    """Motor torque (G, m) of the nominal linear model with the gear rigid."""
    n = model.n_modes
    h = np.asarray(model.modes.coupling, float)
    w = np.asarray(model.modes.omega, float)
    c = np.asarray(model.modal_c, float)
    Ms = model.slow_inertia
    react = np.einsum("i,gim->gm", h * w**2, X[:, :n]) + np.einsum("i,gim->gm", h * c,
                                                                   X[:, n:])
    return ((Ms - h @ h) * acc - react) / model.params.gear_ratio


def _weights(model):
    return np.concatenate([np.asarray(model.modes.omega, float), np.ones(model.n_modes)])


@dataclass
class LinearTransition:
    """The planned family of one transition on the linear beams (module docstring):
    the piece with c = 0, the linear residual r0 of that piece, the torque profiles, and
    the grid they are on."""

    piece: SplineTransition
    r0: np.ndarray
    t: np.ndarray
    tau0: np.ndarray            # motor torque of the c = 0 path on the grid (N m)
    tau_D: np.ndarray           # torque per unit c, (G, 2nk)
    jerk0: np.ndarray           # hub jerk of the c = 0 path, times sqrt(dt)
    jerk_D: np.ndarray          # the same per unit c: |jerk0 + jerk_D c|^2 = int theta'''^2

    def peak_torque(self, c) -> float:
        return float(np.abs(self.tau0 + self.tau_D @ c).max())


def linear_transition(models, start_piece, end_piece, ta, tb, nominal=None, base=None,
                      starts=None) -> LinearTransition:
    """The planned transition family on the linear beams of ``models`` (the design
    payloads), its torque on ``nominal`` (default: the middle design model).  ``base``: a
    hub path to correct on [ta, tb] instead of the Hermite polynomial between the
    neighbouring paths (it must meet their jets at both ends itself); the jerk minimised
    is then the correction's alone (the given path is the user's, not the planner's to
    smooth), else the whole path's.  ``starts``: each design model's beam state (q, dq)
    at ta (default: at rest); its free response is part of what the plan must cancel."""
    models = _check_models(models)
    nominal = models[len(models) // 2] if nominal is None else nominal
    T = float(tb - ta)
    n, k = models[0].n_modes, len(models)
    n_con = 2 * n * k
    w_max = max(float(np.max(m.modes.omega)) for m in models + [nominal])
    n_int = max(math.ceil(T * 2.0 * w_max / math.pi - 1e-9), 4 * (n_con + 2), 12)
    knots = np.concatenate([np.full(DEGREE, ta), np.linspace(ta, tb, n_int + 1),
                            np.full(DEGREE, tb)])
    n_basis = n_int + DEGREE
    free = np.arange(N_ZERO, n_basis - N_ZERO)
    # the grid: a quarter of a knot interval, at most 0.2 / omega_max
    G = max(4 * n_int, math.ceil(T * w_max / 0.2)) + 1
    t = np.linspace(ta, tb, G)
    hg = T / (G - 1)
    eye = np.zeros((n_basis, free.size))
    eye[free, np.arange(free.size)] = 1.0
    basis = BSpline(knots, eye, DEGREE, extrapolate=False)
    A = basis(t)                                    # (G, m) accelerations per coefficient
    A[np.isnan(A)] = 0.0
    # the rigid end conditions: theta_c(tb) = dtheta_c(tb) = 0
    E_rig = np.vstack([basis.antiderivative(2)(tb), basis.antiderivative(1)(tb)])
    given = base is not None
    if not given:
        base = _hermite_legendre(start_piece.jet(ta, ff.JET_ORDER)[:, 0],
                                 end_piece.jet(tb, ff.JET_ORDER)[:, 0], T)
    base_path = base if hasattr(base, "jet") else ff.PolyPiece(ta, T, base)
    a_base = base_path.jet(t, 2)[2]
    # the beam's end states of every design model, per coefficient and for the base
    rows, r0 = [], []
    for i, m in enumerate(models):
        x_end = _propagate(m, np.column_stack([A, a_base]), hg, history=False)
        if starts is not None:
            x_end[:, -1] += scipy.linalg.expm(_modal_blocks(m)[0] * T) @ np.asarray(
                starts[i], float)
        W = _weights(m)[:, None]
        rows.append(W * x_end[:, :-1])
        r0.append(W[:, 0] * x_end[:, -1])
    E_beam = np.vstack(rows)
    # the objective: int theta'''^2 dt (trapezoid weights); the linear torque for its peak
    q = np.full(G, hg)
    q[0] = q[-1] = 0.5 * hg
    jerk = basis.derivative(1)(t)
    jerk[np.isnan(jerk)] = 0.0
    P = jerk * np.sqrt(q)[:, None]
    p0 = (np.zeros(G) if given else base_path.jet(t, 3)[3]) * np.sqrt(q)
    Xn = _propagate(nominal, np.column_stack([A, a_base]), hg)
    tau = _torque(nominal, np.column_stack([A, a_base]), Xn)
    # KKT of min |P s + p0|^2 s.t. E s = f: scaled so that its blocks are comparable
    E = np.vstack([E_rig, E_beam])
    m_free = free.size
    H = P.T @ P
    sH = np.sqrt(np.abs(np.diag(H)).max())
    sE = np.abs(E).max(axis=1, keepdims=True)
    E_s = E / sE * sH
    K = np.zeros((m_free + E.shape[0], m_free + E.shape[0]))
    K[:m_free, :m_free] = H
    K[:m_free, m_free:] = E_s.T
    K[m_free:, :m_free] = E_s
    rhs = np.zeros((K.shape[0], 1 + n_con))
    rhs[:m_free, 0] = -P.T @ p0
    rhs[m_free + 2:, 1:] = (np.eye(n_con) / sE[2:]) * sH
    try:
        sol = scipy.linalg.solve(K, rhs, assume_a="sym")
    except (np.linalg.LinAlgError, scipy.linalg.LinAlgWarning):
        raise DesignError("the transition's end conditions are dependent: two design "
                          "models with the same beam frequencies?") from None
    s0 = np.zeros(n_basis)
    D = np.zeros((n_basis, n_con))
    s0[free] = sol[:m_free, 0]
    D[free] = sol[:m_free, 1:]
    piece = SplineTransition(ta, T, base, knots, s0, D)
    tau_s = tau[:, :-1]
    return LinearTransition(piece, np.concatenate(r0) + E_beam @ s0[free], t,
                            tau[:, -1] + tau_s @ s0[free], tau_s @ D[free],
                            p0 + P @ s0[free], P @ D[free])


def _tip_amplitude(model, dz):
    """Tip amplitude of the free vibration an end-state mismatch dz = (dq, ddq) leaves."""
    n = model.n_modes
    w = model.modes.omega
    return float(sum(abs(model.modes.tip[i]) * math.hypot(dz[i], dz[n + i] / w[i])
                     for i in range(n)))


def _tips(r, weighted_models):
    """Each design model's tip amplitude of a weighted end-state residual r."""
    out, i = [], 0
    for m, w in weighted_models:
        out.append(_tip_amplitude(m, r[i:i + w.size] / w))
        i += w.size
    return out


def _levenberg_marquardt(R, n_c, fd_steps, tipw, objective, tol, max_iter):
    """Solve the plan on the nonlinear beams: least squares of
    g(c) = (tipw R(c) / eps, objective(c)), the tip residuals (m, per design model and
    mode) over ``eps`` = tol / 10 and the hub jerk relative to the c = 0 path's
    (a regulariser: it keeps the steps out of directions that the near-equal
    frequencies of the design models make cheap in residual and dear in motion).

    Levenberg-Marquardt: the residual's Jacobian starts as the identity (exact on the
    linear beams), is updated by Broyden along the steps taken, and is taken by forward
    differences once when no step pays; the damping falls tenfold on a step that pays and
    rises tenfold on one that does not.  Stops when every tip residual is within ``tol``
    and a step gains less than 1e-4 of the cost, or after ``max_iter`` steps.
    Returns (c, r, steps)."""
    eps = 0.1 * tol
    tau0, tau_D = objective
    c = np.zeros(n_c)
    r = R(c)
    # the c = 0 path's jerk, or (a given path, whose own jerk is not counted) that of the
    # linear beams' solution
    scale = max(np.linalg.norm(tau0), np.linalg.norm(tau0 - tau_D @ r), 1e-300)
    Jt = tau_D / scale

    def g(c, r):
        return np.concatenate([tipw * r / eps, (tau0 + tau_D @ c) / scale])

    cost = float(g(c, r) @ g(c, r))
    J = np.eye(n_c)
    lam, fresh, it, refreshed = 1e-6, False, 0, 0
    while it < max_iter:
        A = np.vstack([tipw[:, None] * J / eps, Jt])
        gc = g(c, r)
        H = A.T @ A
        rhs = -A.T @ gc
        step = np.linalg.solve(H + lam * np.diag(np.diag(H)), rhs)
        r_try = R(c + step)
        g_try = g(c + step, r_try)
        cost_try = float(g_try @ g_try)
        if cost_try < cost:
            J += np.outer(r_try - r - J @ step, step) / float(step @ step)
            gain = (cost - cost_try) / cost
            c, r, cost = c + step, r_try, cost_try
            lam, fresh = max(lam * 0.1, 1e-12), False
            it += 1
            if np.max(np.abs(tipw * r)) <= tol and gain < 1e-4:
                break
            continue
        lam *= 10.0
        if lam > 1e3:
            if fresh or refreshed >= 3:
                break
            J = np.empty((r.size, n_c))
            for j in range(n_c):
                e = np.zeros(n_c)
                e[j] = fd_steps[j]
                J[:, j] = (R(c + e) - r) / fd_steps[j]
            lam, fresh, refreshed = 1e-6, True, refreshed + 1
    return c, r, it


def plan_transition(models, start_piece, end_piece, ta, tb, targets, label, nominal=None,
                    tol=0.1 * PLAN_TOLERANCE, max_iter=40, linear=None, starts=None
                    ) -> TransitionPlan:
    """The planned transition that puts every design model's beam on its target at
    tb (module docstring): Newton on the nonlinear beams, chord Jacobian the identity
    (the linear beams'), updated by Broyden, a forward-difference one if no step pays
    (:func:`_levenberg_marquardt`).

    A plan that leaves more than :data:`PLAN_TOLERANCE` of tip vibration in a design
    model is refused with a one-line DesignError that says how far the beams are from
    the linear planning model.  ``starts``: each design model's beam state at ta
    (default: at rest)."""
    tic = time.perf_counter()
    models = _check_models(models)
    lin = (linear_transition(models, start_piece, end_piece, ta, tb, nominal, starts=starts)
           if linear is None else linear)
    piece0 = lin.piece
    beams = [ff.HubDrivenBeam(m) for m in models]
    steps = max(b.step_for(tb - ta)[0] for b in beams)
    t = np.linspace(ta, tb, 2 * steps + 1)
    # jets are affine in c: tabulate the c = 0 path and the jets per unit c
    jets0 = piece0.jet(t, 2)
    n_c = piece0.D.shape[1]
    terms = piece0.unit_jets(t, 2)
    W = [_weights(m) for m in models]
    z_starts = ([np.zeros(2 * models[0].n_modes)] * len(models) if starts is None
                else [np.asarray(z, float) for z in starts])

    def R(c):
        jets = jets0 + np.tensordot(c, terms, 1)
        return np.concatenate([w * (b.run_jets(t, jets, z0).z[-1] - zt)
                               for b, z0, zt, w in zip(beams, z_starts, targets, W,
                                                       strict=True)])

    # forward-difference steps: FD_TIP of tip motion per coefficient
    steps_fd = np.concatenate([np.concatenate([FD_TIP * m.modes.omega / np.maximum(
        np.abs(m.modes.tip), 1e-12)] * 2) for m in models])
    # the tip motion per unit of each residual component (m)
    tipw = np.concatenate([np.concatenate([np.abs(m.modes.tip) / m.modes.omega] * 2)
                           for m in models])
    c, r, it = _levenberg_marquardt(R, n_c, steps_fd, tipw, (lin.jerk0, lin.jerk_D), tol,
                                    max_iter)
    res_tip = _tips(r, list(zip(models, W, strict=True)))
    worst = int(np.argmax(res_tip))
    if res_tip[worst] > PLAN_TOLERANCE:
        nl = np.linalg.norm(R(c) - (lin.r0 + c)) / max(np.linalg.norm(c), 1e-300)
        raise DesignError(f"{label}: the plan leaves {res_tip[worst] * 1e3:.3g} mm of tip "
                          f"vibration in design model {worst + 1} (tip mass "
                          f"{models[worst].params.tip_mass:g} kg), more than "
                          f"{PLAN_TOLERANCE * 1e3:g} mm: the beams are {100 * nl:.2g} % "
                          "off their linear planning model along the correction "
                          "(large deflection); a longer transition deflects them less")
    path = ff.PiecewisePath([ta, tb], [start_piece, piece0.with_coefficients(c), end_piece],
                            label=label)
    _, sv, vt = np.linalg.svd(lin.jerk_D, full_matrices=False)
    return TransitionPlan(path, ta, tb, c, models, res_tip, it, time.perf_counter() - tic,
                          jerk_directions=vt.T[:, ::-1] / sv[::-1],
                          jerk_norm=float(np.linalg.norm(lin.jerk0 + lin.jerk_D @ c)))


def _move_limits(lin, nominal, torque):
    """(peak hub speed rad/s, its limit, peak linear torque N m, feasible) of the
    planned move on the linear beams."""
    c = -lin.r0
    piece = lin.piece.with_coefficients(c)
    speed = float(np.abs(piece.jet(lin.t, 1)[1]).max())
    limit = SPEED_FRACTION * float(nominal.modes.omega[0])
    tau = lin.peak_torque(c)
    return speed, limit, tau, speed <= limit and (torque is None or tau <= torque)


def shortest_planned_move(models, nominal, start, end, t0, duration, torque=None,
                          rel_tol=0.01):
    """The shortest move duration (s) from ``duration`` up whose planned path keeps
    the hub speed within :data:`SPEED_FRACTION` of the first beam frequency and, with
    ``torque``, the linear torque within it."""
    def ok(T):
        lin = linear_transition(models, ff.ConstantPath(start), ff.ConstantPath(end), t0,
                                t0 + T, nominal)
        return _move_limits(lin, nominal, torque)[3]

    lo, hi = float(duration), float(duration)
    for _ in range(40):
        hi *= 1.25
        if ok(hi):
            break
        lo = hi
    else:
        return math.inf
    while hi - lo > rel_tol * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    return hi


def rest_to_rest(models, start=0.0, end=1.0, t0=0.0, duration=1.0, nominal=None,
                 torque=None) -> TransitionPlan:
    """A rest-to-rest hub path that leaves every design model's beam at rest.

    The degree-9 C^4 rest-to-rest polynomial plus the smoothest spline correction
    (module docstring) so that (q, dq) = 0 at t0 + duration for each design model (e.g.
    the Chebyshev nodes of a payload range, :func:`chebyshev_payloads`).  ``nominal``:
    the model whose torque is checked (default: the middle design model); ``torque``:
    the torque the feedforward may use (N m), or None.

    A move too short for its design payloads is refused with a one-line ConfigError that
    gives the physical reason and the shortest move that can be planned: its path would
    swing the hub faster than :data:`SPEED_FRACTION` of the first beam frequency
    (centrifugal stiffening), or need more than ``torque``; the message also gives the
    least peak hub speed, or torque, of *any* hub path that leaves the design payloads
    at rest (:func:`flexarm.control.move_bound.least_peak_speed`, ``least_peak_torque``)
    and, where that too is over, the shortest move any path could make.
    """
    if not (isinstance(duration, int | float) and math.isfinite(duration) and duration > 0):
        raise ConfigError(f"reference.move_duration = {duration} is out of range: must be "
                          "> 0 (s)")
    models = _check_models(models)
    nominal = models[len(models) // 2] if nominal is None else nominal
    zeros = [np.zeros(2 * models[0].n_modes) for _ in models]
    label = (f"rest-to-rest move of {end - start:g} rad "
             f"(reference.move_duration = {duration:g} s)")
    lin = linear_transition(models, ff.ConstantPath(start), ff.ConstantPath(end), t0,
                            t0 + duration, nominal)
    speed, speed_limit, tau, ok = _move_limits(lin, nominal, torque)
    if not ok:
        raise ConfigError(_too_short(models, nominal, start, end, t0, duration, torque,
                                     speed, speed_limit, tau))
    return plan_transition(models, ff.ConstantPath(start), ff.ConstantPath(end), t0,
                           t0 + duration, zeros, label, nominal, linear=lin)


def _too_short(models, nominal, start, end, t0, duration, torque, speed, speed_limit, tau):
    """The one-line reason a move cannot be planned in ``duration``, with its bounds."""
    pay = sorted(float(m.params.tip_mass) for m in models)
    what = (f"every design payload ({pay[0]:.3g}-{pay[-1]:.3g} kg)" if len(pay) > 1
            else f"the payload ({pay[0]:.3g} kg)")
    reasons = []
    if speed > speed_limit:
        bound = least_peak_speed(models, end - start, duration)
        extra = f"; any hub path that leaves them at rest swings it at {bound:.3g} rad/s or more"
        if bound > speed_limit:
            extra += (", so no path can keep under that speed: the shortest move that could is "
                      f"{shortest_move_at_speed(models, end - start, speed_limit, duration):.3g}"
                      " s")
        reasons.append(f"swings the hub at {speed:.3g} rad/s, above a third of the first "
                       f"beam frequency ({speed_limit:.3g} rad/s), where centrifugal "
                       f"stiffening takes the beam out of the planner's linear range{extra}")
    if torque is not None and tau > torque:
        bound = least_peak_torque(nominal, models, end - start, duration)
        extra = f"; any hub path needs at least {bound:.3g} N m"
        if bound > torque:
            extra += (", so no path can: the shortest that could is "
                      f"{shortest_move(nominal, models, end - start, torque, duration):.3g} s")
        reasons.append(f"needs {tau:.3g} N m of motor torque, above the {torque:.3g} N m "
                       f"the feedforward may use{extra}")
    T_min = shortest_planned_move(models, nominal, start, end, t0, duration, torque)
    return (f"reference.move_duration = {duration:g} s is too short for a {end - start:g} "
            f"rad move that leaves {what} at rest: its planned path "
            + "; and it ".join(reasons)
            + f"; the shortest move this planner makes is {T_min:.3g} s (or narrow "
            "controller.rig.payload_min / payload_max)")


def start_from_rest(models, reference, t_join=None, theta0=0.0, orbits=None
                    ) -> TransitionPlan:
    """A hub path from rest at theta0 (t = 0) that joins a periodic reference at t_join
    (C^4) with every design model's beam on its own periodic orbit; the exact reference
    after t_join.

    Rule: t_join = one period (1 s for the paper's sine): the transition must be over
    before the metrics start, and the longest transition is the gentlest.
    """
    path_ref, T = ff._require_periodic(reference)
    models = _check_models(models)
    if orbits is None:
        orbits = [ff.periodic_orbit(m, path_ref) for m in models]
    t_join = T if t_join is None else float(t_join)
    if not (math.isfinite(t_join) and t_join > 0):
        raise ConfigError(f"feedforward.t_join = {t_join} is out of range: must be > 0 (s)")
    targets = [o.state(t_join) for o in orbits]
    plan = plan_transition(models, ff.ConstantPath(theta0), path_ref, 0.0, t_join, targets,
                           f"start from rest onto the {path_ref.describe()}")
    plan.orbits = orbits
    return plan


def plan_moves(models, waypoints, starts, durations, nominal=None, torque=None
               ) -> TransitionPlan:
    """Rest-to-rest moves between ``waypoints`` (rad), move i on [starts[i], starts[i] +
    durations[i]], the hub held between them: each move planned by :func:`rest_to_rest`,
    so that every design model's beam is at rest at each move's end and the moves do not
    pass vibration on to each other.  The plan's coefficients are the moves' in order."""
    models = _check_models(models)
    nominal = models[len(models) // 2] if nominal is None else nominal
    plans = [rest_to_rest(models, a, b, t0, T, nominal, torque) for a, b, t0, T in
             zip(waypoints[:-1], waypoints[1:], starts, durations, strict=True)]
    pieces, breaks = [ff.ConstantPath(waypoints[0])], []
    for p, b in zip(plans, waypoints[1:], strict=True):
        pieces += [p.path.pieces[1], ff.ConstantPath(b)]
        breaks += [p.t_start, p.t_end]
    if np.any(np.diff(breaks) < 0):
        raise ConfigError("reference.holds must be >= 0 (s): the moves overlap")
    label = (f"sequence of {len(plans)} moves through {', '.join(f'{w:g}' for w in waypoints)}"
             " rad")
    path = ff.PiecewisePath(breaks, pieces, label=label)
    return TransitionPlan(
        path, plans[0].t_start, plans[-1].t_end,
        np.concatenate([p.coefficients for p in plans]), models,
        [max(v) for v in zip(*(p.residual_tip for p in plans), strict=True)],
        sum(p.iterations for p in plans), sum(p.seconds for p in plans),
        jerk_directions=scipy.linalg.block_diag(*(p.jerk_directions for p in plans)),
        jerk_norm=float(np.sqrt(sum(p.jerk_norm**2 for p in plans))))


def suppress_vibration(models, path, ta, tb, nominal=None, label="") -> TransitionPlan:
    """A given hub path on [ta, tb], from rest to rest, plus the minimum-jerk correction
    that leaves every design model's beam at rest at tb (the path is the base of the
    transition, :func:`linear_transition`); the hub holds its end angle after.

    A correction that would swing the hub faster than :data:`SPEED_FRACTION` of the
    first beam frequency is refused in one line (a path that excites the beam too hard
    for its length to be made quiet by a small change)."""
    models = _check_models(models)
    nominal = models[len(models) // 2] if nominal is None else nominal
    first, last = (float(path.jet(t, 0)[0, 0]) for t in (ta, tb))
    start, end = ff.ConstantPath(first), ff.ConstantPath(last)
    lin = linear_transition(models, start, end, ta, tb, nominal, base=path)
    corr = lin.piece.with_coefficients(-lin.r0).jet(lin.t, 1) - path.jet(lin.t, 1)
    speed, limit = float(np.abs(corr[1]).max()), SPEED_FRACTION * float(nominal.modes.omega[0])
    if speed > limit:
        raise ConfigError(f"reference.file: the path {label or path.describe()} leaves the beam "
                          f"ringing so hard that the correction that stills it swings the hub "
                          f"at {speed:.3g} rad/s off the path, above a third of the first beam "
                          f"frequency ({limit:.3g} rad/s); slow the path down")
    zeros = [np.zeros(2 * models[0].n_modes) for _ in models]
    plan = plan_transition(models, start, end, ta, tb, zeros, label or path.describe(),
                           nominal, linear=lin)
    piece = plan.path.pieces[1]
    plan.path_deviation = float(np.abs(piece.jet(lin.t, 0)[0] - path.jet(lin.t, 0)[0]).max())
    return plan
