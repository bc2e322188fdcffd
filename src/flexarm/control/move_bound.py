r"""How fast a move can leave every payload of a range at rest: the least peak motor
torque of *any* hub path, as a linear programme.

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
from scipy.optimize import linprog

from ..errors import DesignError

__all__ = ["least_peak_torque", "shortest_move"]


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


def least_peak_torque(nominal, models, move, T, n=160, return_path=False):
    """The least peak motor torque (N m) of any hub path that moves the hub by ``move``
    rad in T s from rest to rest and leaves each of ``models`` (design payloads) at rest,
    on the linear beams with the gear rigid (module docstring).

    ``return_path``: also (t, a), the optimal piecewise-constant hub acceleration.
    inf if the LP has no solution on the grid.
    """
    T = float(T)
    t = np.linspace(0.0, T, n + 1)
    A_eq = [np.diff(t), 0.5 * ((T - t[:-1])**2 - (T - t[1:])**2)]
    b_eq = [0.0, float(move)]
    for m in models:
        w, zeta, wd = _oscillator(m)
        for i in range(w.size):
            v = _kernel_integrals(complex(-zeta[i] * w[i], wd[i]), T, t)
            s = max(np.abs(v).max(), 1e-300)
            A_eq += [v.imag / s, v.real / s]
            b_eq += [0.0, 0.0]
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
    R = np.vstack(rows)
    scale = np.abs(R).max()
    R = R / scale
    cost = np.zeros(n + 1)
    cost[-1] = 1.0
    ones = -np.ones((R.shape[0], 1))
    A_ub = np.vstack([np.hstack([R, ones]), np.hstack([-R, ones])])
    A_eq = np.hstack([np.array(A_eq), np.zeros((len(A_eq), 1))])
    res = linprog(cost, A_ub=A_ub, b_ub=np.zeros(A_ub.shape[0]), A_eq=A_eq, b_eq=b_eq,
                  bounds=[(None, None)] * (n + 1), method="highs")
    peak = float(res.x[-1] * scale) if res.status == 0 else math.inf
    if return_path:
        return peak, (t, res.x[:-1] if res.status == 0 else None)
    return peak


def shortest_move(nominal, models, move, torque, T_start, rel_tol=0.01, n=160):
    """The shortest T (s) at which :func:`least_peak_torque` is within ``torque`` N m,
    found by doubling from ``T_start`` and then bisecting to ``rel_tol``."""
    if not torque > 0:
        raise DesignError(f"no move is possible with a torque of {torque:g} N m")
    lo, hi = None, float(T_start)
    for _ in range(20):
        if least_peak_torque(nominal, models, move, hi, n) <= torque:
            break
        lo, hi = hi, 2.0 * hi
    else:
        return math.inf
    lo = 0.0 if lo is None else lo
    while hi - lo > rel_tol * hi:
        mid = 0.5 * (lo + hi)
        if mid > 0 and least_peak_torque(nominal, models, move, mid, n) <= torque:
            hi = mid
        else:
            lo = mid
    return hi
