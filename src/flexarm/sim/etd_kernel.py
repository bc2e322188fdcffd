"""Compiled ETDRK4 steps between samples, one per plant kind (:class:`flexarm.sim.ETD4`).

x' = A x + N(x, t): A the plant's linearisation at rest, N the rest (``etd`` is the
(7, ns, ns) array of :func:`flexarm.sim.integrator.etd_matrices`: A, e^{Ah}, e^{Ah/2},
(h/2) phi_1(Ah/2) and the three weights).  The top half of N is identically zero, since
A's top rows are [0 I] (the rates), so only its bottom half, nd = n + 2 values per stage
(the accelerations minus their linear part), is stored and multiplied: about
3 ns^2 + 6 ns nd multiply-adds per step on top of the four RHS evaluations (400 at n = 2,
against the elastica RHS's several thousand).

Written out once per plant kind with its right-hand side inlined, as the RK4 loops of
:mod:`flexarm.arm.kernel` are (one loop choosing the RHS per stage runs about 1.5x
slower).  ``work`` is (5, ns): rows 0-2 the stage points a, b, c, row 3 the RHS, row 4
the new state; ``nw`` is (4, nd): N at x, a, b, c.
"""

from __future__ import annotations

from numba import njit

from .. import _jit  # noqa: F401  (sets the cache folder before any @njit)
from ..arm.kernel import (
    KIND_ELASTICA,
    KIND_STIFFENED,
    SP_KIND,
    elastica_rhs,
    mode_count,
    quadratic_rhs,
    stiffened_rhs,
)

# indices into ``etd`` (flexarm.sim.integrator.etd_matrices)
EX_A, EX_E, EX_E2, EX_P, EX_F1, EX_F2, EX_F3 = range(7)


@njit(cache=True, inline="always")
def _remainder(etd, x, f, nd, ns, nw, r):
    """nw[r] = f[nd:] - A[nd:] x, the bottom half of N."""
    for i in range(nd):
        a = f[nd + i]
        for j in range(ns):
            a -= etd[EX_A, nd + i, j] * x[j]
        nw[r, i] = a


@njit(cache=True, inline="always")
def _stage_point(etd, x, nw, r1, c1, r2, c2, nd, ns, out):
    """out = e^{Ah/2} x + (h/2) phi_1(Ah/2) (c1 N[r1] + c2 N[r2])."""
    for i in range(ns):
        a = 0.0
        for j in range(ns):
            a += etd[EX_E2, i, j] * x[j]
        for j in range(nd):
            a += etd[EX_P, i, nd + j] * (c1 * nw[r1, j] + c2 * nw[r2, j])
        out[i] = a


@njit(cache=True, inline="always")
def _combine(etd, x, nw, nd, ns, work):
    """x <- e^{Ah} x + F1 N(x) + 2 F2 (N(a) + N(b)) + F3 N(c)."""
    for i in range(ns):
        a = 0.0
        for j in range(ns):
            a += etd[EX_E, i, j] * x[j]
        for j in range(nd):
            a += (etd[EX_F1, i, nd + j] * nw[0, j]
                  + 2.0 * etd[EX_F2, i, nd + j] * (nw[1, j] + nw[2, j])
                  + etd[EX_F3, i, nd + j] * nw[3, j])
        work[4, i] = a
    for i in range(ns):
        x[i] = work[4, i]


@njit(cache=True, inline="always")
def _next_point(st, etd, x, nw, nd, ns, work):
    """The stage point after stage st: a = E2 x + P N(x), b = E2 x + P N(a),
    c = E2 a + P (2 N(b) - N(x))."""
    if st == 0:
        _stage_point(etd, x, nw, 0, 1.0, 0, 0.0, nd, ns, work[0])
    elif st == 1:
        _stage_point(etd, x, nw, 1, 1.0, 1, 0.0, nd, ns, work[1])
    elif st == 2:
        _stage_point(etd, work[0], nw, 2, 2.0, 0, -1.0, nd, ns, work[2])


@njit(cache=True, error_model="numpy")
def etd4_elastica(t, x, tau_m, hstep, nsteps, sp, h, w2, mc, C, pm, pphi, pD, pb, pS, em, et,
                  er, ex, ez, wk, nm, dp, entry, etd, work, nw):
    nd = mode_count(h, nm) + 2
    ns = 2 * nd
    for _ in range(nsteps):
        for st in range(4):  # one call site: the RHS is inlined once
            xs = x if st == 0 else work[st - 1]
            ts = t if st == 0 else t + (hstep if st == 3 else 0.5 * hstep)
            elastica_rhs(ts, xs, tau_m, sp, h, w2, mc, C, pm, pphi, pD, pb, pS, em, et, er,
                         ex, ez, wk, nm, dp, entry, work[3])
            _remainder(etd, xs, work[3], nd, ns, nw, st)
            _next_point(st, etd, x, nw, nd, ns, work)
        _combine(etd, x, nw, nd, ns, work)
        t += hstep
    return t


@njit(cache=True, error_model="numpy")
def etd4_stiffened(t, x, tau_m, hstep, nsteps, sp, h, w2, mc, C, pm, pphi, pD, pb, pS, em, et,
                   er, ex, ez, wk, nm, dp, entry, etd, work, nw):
    nd = mode_count(h, nm) + 2
    ns = 2 * nd
    for _ in range(nsteps):
        for st in range(4):
            xs = x if st == 0 else work[st - 1]
            ts = t if st == 0 else t + (hstep if st == 3 else 0.5 * hstep)
            stiffened_rhs(ts, xs, tau_m, sp, h, w2, mc, C, pm, pphi, pD, pb, pS, em, et, er,
                          ex, ez, wk, nm, dp, entry, work[3])
            _remainder(etd, xs, work[3], nd, ns, nw, st)
            _next_point(st, etd, x, nw, nd, ns, work)
        _combine(etd, x, nw, nd, ns, work)
        t += hstep
    return t


@njit(cache=True, error_model="numpy")
def etd4_quadratic(t, x, tau_m, hstep, nsteps, sp, h, w2, mc, C, pm, pphi, pD, pb, pS, em, et,
                   er, ex, ez, wk, nm, dp, entry, etd, work, nw):
    nd = mode_count(h, nm) + 2
    ns = 2 * nd
    for _ in range(nsteps):
        for st in range(4):
            xs = x if st == 0 else work[st - 1]
            ts = t if st == 0 else t + (hstep if st == 3 else 0.5 * hstep)
            quadratic_rhs(ts, xs, tau_m, sp, h, w2, mc, C, pm, pphi, pD, pb, pS, em, et, er,
                          ex, ez, wk, nm, dp, entry, work[3])
            _remainder(etd, xs, work[3], nd, ns, nw, st)
            _next_point(st, etd, x, nw, nd, ns, work)
        _combine(etd, x, nw, nd, ns, work)
        t += hstep
    return t


@njit(cache=True)
def etd4_steps(t, x, tau_m, hstep, nsteps, sp, h, w2, mc, C, pm, pphi, pD, pb, pS, em, et, er,
               ex, ez, wk, nm, dp, entry, etd, work, nw):
    """Advance x in place by ``nsteps`` ETDRK4 steps of size ``hstep`` (``etd`` built for
    that step), the torque held (ZOH).  Flexible plants only (the rigid plant has no stiff
    linear part; :class:`flexarm.sim.ETD4` refuses it)."""
    kind = sp[SP_KIND]
    if kind == KIND_ELASTICA:
        return etd4_elastica(t, x, tau_m, hstep, nsteps, sp, h, w2, mc, C, pm, pphi, pD, pb,
                             pS, em, et, er, ex, ez, wk, nm, dp, entry, etd, work, nw)
    if kind == KIND_STIFFENED:
        return etd4_stiffened(t, x, tau_m, hstep, nsteps, sp, h, w2, mc, C, pm, pphi, pD, pb,
                              pS, em, et, er, ex, ez, wk, nm, dp, entry, etd, work, nw)
    return etd4_quadratic(t, x, tau_m, hstep, nsteps, sp, h, w2, mc, C, pm, pphi, pD, pb, pS,
                          em, et, er, ex, ez, wk, nm, dp, entry, etd, work, nw)
