r"""How fast a move can leave every payload of a range at rest: the least peak motor
torque, and the least peak hub speed, of *any* hub path, as linear programmes.

With the gear rigid and the beams linear, a hub acceleration :math:`a(t)` on
:math:`[0, T]` from rest moves the hub by :math:`\int_0^T (T - t)\,a\,dt` and ends at rest
when :math:`\int_0^T a\,dt = 0`; the beam of design model p ends at rest when, for every
mode i,

.. math::

    \int_0^T a(t)\,e^{-\zeta_i\omega_i(T - t)}\,\{\sin, \cos\}(\omega_{d,i}(T - t))\,dt = 0 ,

and the motor torque of the nominal model is the linear functional
:math:`N\tau_M(t) = (M_s - h^T h)\,a(t) - h^T(\Omega^2 q + 2Z\Omega\dot q)(t)` of a.  With
a piecewise constant on n intervals (the equalities integrated exactly per interval, the
torque checked at both ends of every interval), the least :math:`\max|\tau_M|` over all a
is a linear programme (scipy's HiGHS).  It is linear in the move's size, and falls as T
grows; :func:`shortest_move` bisects T for a torque.

This is the bound any planner works against: the planned paths of
:mod:`flexarm.control.transition` are smooth and least-squares, and need some three
times the LP's peak on short moves.  It is exact for the model stated (to the grid's
T/n); the gear's twist (a mode at several kHz) and the beams' nonlinearity are left out.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse
from scipy.optimize import linprog

from ..errors import DesignError

__all__ = ["least_peak_torque", "least_peak_speed", "shortest_move", "shortest_move_at_speed"]


def _oscillator(model):
    w = np.asarray(model.modes.omega, float)
    zeta = np.asarray(model.modal_c, float) / (2.0 * w)
    return w, zeta, w * np.sqrt(np.maximum(1.0 - zeta**2, 0.0))


def _kernel_integrals(lam, T, t):
    """int over each interval [t_j, t_j+1] of exp(lam (T - s)) ds, complex lam."""
    if lam == 0:
        return np.diff(t)
    return (np.exp(lam * (T - t[:-1])) - np.exp(lam * (T - t[1:]))) / lam


def _response_matrix(lam, t_obs, t):
    """R[k, j] = int_{t_j}^{t_j+1, <= t_obs[k]} exp(lam (t_obs[k] - s)) ds (causal)."""
    lo, hi = t[:-1][None, :], t[1:][None, :]
    to = t_obs[:, None]
    hi_c = np.minimum(hi, to)
    live = hi_c > lo
    out = (np.exp(lam * (to - lo)) - np.exp(lam * (to - hi_c))) / lam
    return np.where(live, out, 0.0)


def _rest_constraints(models, move, T, t):
    """(A_eq, b_eq) over the piecewise-constant hub acceleration on the grid t: the hub
    moves by ``move`` from rest to rest, and every mode of every model ends at rest
    (module docstring; each beam row scaled to unit size)."""
    A_eq = [np.diff(t), 0.5 * ((T - t[:-1])**2 - (T - t[1:])**2)]
    b_eq = [0.0, float(move)]
    for m in models:
        w, zeta, wd = _oscillator(m)
        for i in range(w.size):
            v = _kernel_integrals(complex(-zeta[i] * w[i], wd[i]), T, t)
            s = max(np.abs(v).max(), 1e-300)
            A_eq += [v.imag / s, v.real / s]
            b_eq += [0.0, 0.0]
    return np.array(A_eq), np.array(b_eq)


def _minimax(R, A_eq, b_eq):
    """min max |R a| over a with A_eq a = b_eq, as a linear programme: (peak, a), or
    (inf, None) if it has no solution."""
    n = R.shape[1]
    scale = np.abs(R).max()
    R = R / scale
    cost = np.zeros(n + 1)
    cost[-1] = 1.0
    ones = -np.ones((R.shape[0], 1))
    A_ub = np.vstack([np.hstack([R, ones]), np.hstack([-R, ones])])
    A_eq = np.hstack([A_eq, np.zeros((A_eq.shape[0], 1))])
    res = linprog(cost, A_ub=A_ub, b_ub=np.zeros(A_ub.shape[0]), A_eq=A_eq, b_eq=b_eq,
                  bounds=[(None, None)] * (n + 1), method="highs")
    if res.status != 0:
        return math.inf, None
    return float(res.x[-1] * scale), res.x[:-1]


def least_peak_torque(nominal, models, move, T, n=160, return_path=False):
    """The least peak motor torque (N m) of any hub path that moves the hub by ``move``
    rad in T s from rest to rest and leaves each of ``models`` (design payloads) at rest,
    on the linear beams with the gear rigid (module docstring).

    ``return_path``: also (t, a), the optimal piecewise-constant hub acceleration.
    inf if the LP has no solution on the grid.
    """
    T = float(T)
    t = np.linspace(0.0, T, n + 1)
    A_eq, b_eq = _rest_constraints(models, move, T, t)
    # the torque at both ends of every interval (a is the interval's value at each)
    w, zeta, wd = _oscillator(nominal)
    h = np.asarray(nominal.modes.coupling, float)
    Ms = nominal.slow_inertia
    N = nominal.params.gear_ratio
    rows = []
    for t_obs, own in ((t[:-1], np.eye(n)), (t[1:], np.eye(n))):
        Rk = (Ms - h @ h) * own
        for i in range(w.size):
            lam = complex(-zeta[i] * w[i], wd[i])
            g = _response_matrix(lam, t_obs, t)      # int exp(lam (t - s)) ds
            # q_i = -h_i int e^{-zeta w (t-s)} sin(wd (t-s)) / wd a ds
            q = -h[i] * g.imag / wd[i]
            dq = -h[i] * (g.real - zeta[i] * w[i] / wd[i] * g.imag)
            Rk = Rk - h[i] * (w[i]**2 * q + 2.0 * zeta[i] * w[i] * dq)
        rows.append(Rk / N)
    peak, a = _minimax(np.vstack(rows), A_eq, b_eq)
    if return_path:
        return peak, (t, a)
    return peak


def least_peak_speed(models, move, T, n=1000, return_path=False):
    r"""The least peak hub speed (rad/s) of any hub path that moves the hub by ``move``
    rad in T s from rest to rest and leaves each of ``models`` at rest, on the linear
    beams with the gear rigid.

    In the hub speed v (v(0) = v(T) = 0), the beam conditions of the module docstring
    integrate by parts to :math:`\int_0^T v(t)\,e^{\lambda_i (T - t)}\,dt = 0` for every
    mode's :math:`\lambda_i = -\zeta_i\omega_i + i\,\omega_{d,i}` and the move to
    :math:`\int_0^T v\,dt = \theta`: the least :math:`\max|v|` under finitely many
    linear moments, whose dual is an L1 approximation,

    .. math::

        \min \max_t |v| = \frac{|\theta|}{\min_c \int_0^T \bigl|1 + \textstyle\sum_j
        c_j \phi_j(t)\bigr|\,dt},

    :math:`\phi_j` the real and imaginary parts of the :math:`e^{\lambda_i (T - t)}`
    (the end conditions v(0) = v(T) = 0 hold in the limit of short ramps, which change
    no moment).  The optimal speed is bang-bang, :math:`\pm` the bound with the sign of
    :math:`1 + \sum c_j \phi_j`: the bound is that of any path, smooth or not.  The L1
    problem is a linear programme on ``n`` trapezoid nodes (scipy's HiGHS), exact to the
    quadrature (1e-4 relative at the default n on Table I's five payloads).  Leaving k
    payloads of close frequencies at rest in a short move takes hub motion at those
    frequencies, and its size grows fast as the move shortens; the planner's speed rule
    (:data:`flexarm.control.transition.SPEED_FRACTION`) is checked against its own path,
    this against every path.

    ``return_path``: also (t, v), the optimal speed on the nodes.  inf for a model with
    a mode that does not oscillate (zero frequency, or damped critically or more), which
    this bound does not treat.
    """
    T = float(T)
    t = np.linspace(0.0, T, n)
    wq = np.full(n, T / (n - 1))
    wq[0] = wq[-1] = 0.5 * T / (n - 1)
    cols = []
    for m in models:
        w, zeta, wd = _oscillator(m)
        for i in range(w.size):
            if not wd[i] > 0:
                return (math.inf, (t, None)) if return_path else math.inf
            e = np.exp(complex(-zeta[i] * w[i], wd[i]) * (T - t))
            cols += [e.real / np.abs(e.real).max(), e.imag / np.abs(e.imag).max()]
    Phi = np.array(cols).T if cols else np.zeros((n, 0))
    k = Phi.shape[1]
    # min sum wq e  s.t.  -e <= 1 + Phi c <= e   (variables c, then e >= 0)
    eye = scipy.sparse.identity(n, format="csr")
    A_ub = scipy.sparse.vstack([scipy.sparse.hstack([Phi, -eye]),
                                scipy.sparse.hstack([-Phi, -eye])], format="csr")
    b_ub = np.concatenate([-np.ones(n), np.ones(n)])
    res = linprog(np.concatenate([np.zeros(k), wq]), A_ub=A_ub, b_ub=b_ub,
                  bounds=[(None, None)] * k + [(0, None)] * n, method="highs")
    if res.status != 0:
        return (math.inf, (t, None)) if return_path else math.inf
    g = 1.0 + Phi @ res.x[:k]
    peak = abs(float(move)) / float(wq @ np.abs(g))
    if return_path:
        # the optimal speed is the L1 programme's dual, u in [-1, 1] with the moments
        # int u phi_j = 0 and int u = |g|_1 (sign(g) alone is not: the columns of close
        # payloads are nearly dependent, and g nearly vanishes between its sign changes)
        y = res.ineqlin.marginals
        u = (y[n:] - y[:n]) / wq
        return peak, (t, peak * u * math.copysign(1.0, move))
    return peak


def _shortest(bound, limit, T_start, rel_tol):
    """The shortest T at which bound(T) <= limit: doubling from T_start, then bisection
    to rel_tol (bound falls as T grows)."""
    lo, hi = None, float(T_start)
    for _ in range(20):
        if bound(hi) <= limit:
            break
        lo, hi = hi, 2.0 * hi
    else:
        return math.inf
    lo = 0.0 if lo is None else lo
    while hi - lo > rel_tol * hi:
        mid = 0.5 * (lo + hi)
        if mid > 0 and bound(mid) <= limit:
            hi = mid
        else:
            lo = mid
    return hi


def shortest_move(nominal, models, move, torque, T_start, rel_tol=0.01, n=160):
    """The shortest T (s) at which :func:`least_peak_torque` is within ``torque`` N m,
    found by doubling from ``T_start`` and then bisecting to ``rel_tol``."""
    if not torque > 0:
        raise DesignError(f"no move is possible with a torque of {torque:g} N m")
    return _shortest(lambda T: least_peak_torque(nominal, models, move, T, n), torque,
                     T_start, rel_tol)


def shortest_move_at_speed(models, move, speed, T_start, rel_tol=0.01, n=1000):
    """The shortest T (s) at which :func:`least_peak_speed` is within ``speed`` rad/s."""
    if not speed > 0:
        raise DesignError(f"no move is possible with a hub speed of {speed:g} rad/s")
    return _shortest(lambda T: least_peak_speed(models, move, T, n), speed, T_start,
                     rel_tol)
