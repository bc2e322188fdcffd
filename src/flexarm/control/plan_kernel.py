"""Compiled beam motion under a prescribed hub path: the core of the model-based feedforward.

With the hub angle prescribed, the link's accelerations are affine in the torque on the
hub, f: ``acc(f) = acc(0) + f (acc(1) - acc(0))`` (the mass matrix does not depend on f).
Two evaluations of the plant's own compiled right-hand side (:mod:`flexarm.arm.kernel`,
gear relaxed, f entered as a joint torque) therefore give both the beam's accelerations
and the hub torque F that keeps the hub on its path: the torque the gear must transmit.
Any plant kind of the kernel works, with no equations written twice.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .. import _jit  # noqa: F401  (sets the cache folder before any @njit)
from ..arm.kernel import (
    ENTRY_JOINT,
    KIND_ELASTICA,
    KIND_STIFFENED,
    SP_KIND,
    SP_N,
    elastica_rhs,
    quadratic_rhs,
    stiffened_rhs,
)


@njit(cache=True, inline="always")
def _hub_state(x, zt, path, jj, N, n, nd):
    """The plant state with the hub on the path (gear relaxed) and the beam at zt."""
    th = path[jj, 0]
    dth = path[jj, 1]
    x[0] = N * th
    x[1] = th
    x[nd] = N * dth
    x[nd + 1] = dth
    for i in range(n):
        x[2 + i] = zt[i]
        x[nd + 2 + i] = zt[n + i]


@njit(cache=True, inline="always")
def _hub_torque(ddth, zt, d0, d1, kst, n, nd):
    """F from the affine accelerations d0 (hub torque 0) and d1 (1); kst = dz/dt."""
    F = (ddth - d0[nd + 1]) / (d1[nd + 1] - d0[nd + 1])
    for i in range(n):
        kst[i] = zt[n + i]
        kst[n + i] = d0[nd + 2 + i] + F * (d1[nd + 2 + i] - d0[nd + 2 + i])
    return F


@njit(cache=True, inline="always")
def _stage_state(z, k, st, hstep, zt, n2):
    """RK4 stage input z + c k[st-1]; returns the index offset of its time (0, 1, 1, 2)."""
    if st == 0:
        for i in range(n2):
            zt[i] = z[i]
        return 0
    c = hstep if st == 3 else 0.5 * hstep
    for i in range(n2):
        zt[i] = z[i] + c * k[st - 1, i]
    return 2 if st == 3 else 1


@njit(cache=True, inline="always")
def _record(s, z, F, k, out_z, out_F, out_ddq, n):
    out_F[s] = F
    for i in range(2 * n):
        out_z[s, i] = z[i]
    for i in range(n):
        out_ddq[s, i] = k[0, n + i]


@njit(cache=True, inline="always")
def _advance(z, k, hstep, n2):
    for i in range(n2):
        z[i] += hstep / 6.0 * (k[0, i] + 2.0 * k[1, i] + 2.0 * k[2, i] + k[3, i])


# One kernel per plant kind, each with its right-hand side inlined at one call site: a
# branch between kinds inside the stage loop ran 3.5x slower (measured, as for the RK4 of
# flexarm.arm.kernel).  The steps around the call are the shared inline helpers above.
@njit(cache=True, error_model="numpy", nogil=True)
def beam_stiffened(z0, path, hstep, sp, h, w2, mc, C, pm, pphi, pD, pb, pS, em, et, er, ex,
                   ez, wk, nm, out_z, out_F, out_ddq):
    """RK4 of the beam (q, dq) under the hub path, ``"stiffened"`` (see beam_under_hub)."""
    n2 = z0.shape[0]
    n, nd, N = n2 // 2, n2 // 2 + 2, sp[SP_N]
    x, d, k, zt, z = np.zeros(n2 + 4), np.empty((2, n2 + 4)), np.empty((4, n2)), \
        np.empty(n2), z0.copy()
    dps = np.array([[1.0, 0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0, 1.0]])
    m = (path.shape[0] - 1) // 2
    for s in range(m + 1):
        for st in range(4 if s < m else 1):
            jj = 2 * s + _stage_state(z, k, st, hstep, zt, n2)
            _hub_state(x, zt, path, jj, N, n, nd)
            for w in range(2):   # the hub torque as a joint torque: 0, then 1
                stiffened_rhs(0.0, x, 0.0, sp, h, w2, mc, C, pm, pphi, pD, pb, pS, em, et, er,
                              ex, ez, wk, nm, dps[w], ENTRY_JOINT, d[w])
            F = _hub_torque(path[jj, 2], zt, d[0], d[1], k[st], n, nd)
            if st == 0:
                _record(s, z, F, k, out_z, out_F, out_ddq, n)
        if s < m:
            _advance(z, k, hstep, n2)


@njit(cache=True, error_model="numpy", nogil=True)
def beam_quadratic(z0, path, hstep, sp, h, w2, mc, C, pm, pphi, pD, pb, pS, em, et, er, ex,
                   ez, wk, nm, out_z, out_F, out_ddq):
    """RK4 of the beam (q, dq) under the hub path, the quadratic models."""
    n2 = z0.shape[0]
    n, nd, N = n2 // 2, n2 // 2 + 2, sp[SP_N]
    x, d, k, zt, z = np.zeros(n2 + 4), np.empty((2, n2 + 4)), np.empty((4, n2)), \
        np.empty(n2), z0.copy()
    dps = np.array([[1.0, 0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0, 1.0]])
    m = (path.shape[0] - 1) // 2
    for s in range(m + 1):
        for st in range(4 if s < m else 1):
            jj = 2 * s + _stage_state(z, k, st, hstep, zt, n2)
            _hub_state(x, zt, path, jj, N, n, nd)
            for w in range(2):   # the hub torque as a joint torque: 0, then 1
                quadratic_rhs(0.0, x, 0.0, sp, h, w2, mc, C, pm, pphi, pD, pb, pS, em, et, er,
                              ex, ez, wk, nm, dps[w], ENTRY_JOINT, d[w])
            F = _hub_torque(path[jj, 2], zt, d[0], d[1], k[st], n, nd)
            if st == 0:
                _record(s, z, F, k, out_z, out_F, out_ddq, n)
        if s < m:
            _advance(z, k, hstep, n2)


@njit(cache=True, error_model="numpy", nogil=True)
def beam_elastica(z0, path, hstep, sp, h, w2, mc, C, pm, pphi, pD, pb, pS, em, et, er, ex,
                  ez, wk, nm, out_z, out_F, out_ddq):
    """RK4 of the beam (q, dq) under the hub path, ``"elastica"`` (see beam_under_hub)."""
    n2 = z0.shape[0]
    n, nd, N = n2 // 2, n2 // 2 + 2, sp[SP_N]
    x, d, k, zt, z = np.zeros(n2 + 4), np.empty((2, n2 + 4)), np.empty((4, n2)), \
        np.empty(n2), z0.copy()
    dps = np.array([[1.0, 0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0, 1.0]])
    m = (path.shape[0] - 1) // 2
    for s in range(m + 1):
        for st in range(4 if s < m else 1):
            jj = 2 * s + _stage_state(z, k, st, hstep, zt, n2)
            _hub_state(x, zt, path, jj, N, n, nd)
            for w in range(2):   # the hub torque as a joint torque: 0, then 1
                elastica_rhs(0.0, x, 0.0, sp, h, w2, mc, C, pm, pphi, pD, pb, pS, em, et, er,
                             ex, ez, wk, nm, dps[w], ENTRY_JOINT, d[w])
            F = _hub_torque(path[jj, 2], zt, d[0], d[1], k[st], n, nd)
            if st == 0:
                _record(s, z, F, k, out_z, out_F, out_ddq, n)
        if s < m:
            _advance(z, k, hstep, n2)


def beam_under_hub(z0, path, hstep, sp, *arrays):
    """Classical RK4 of the beam state z = (q, dq) with the hub on a prescribed path.

    ``path`` (2m + 1, 3): theta, dtheta, ddtheta at t0 + j hstep / 2 (the RK4 stages'
    times); m = (len(path) - 1) / 2 steps.  ``arrays`` are the rest of the plant arrays
    (:meth:`flexarm.arm.ArmModel.kernel_arrays`) and then ``out_z`` (m + 1, 2n),
    ``out_F`` (m + 1,), ``out_ddq`` (m + 1, n): z, the hub torque F and ddq at the m + 1
    step times.
    """
    kind = int(sp[SP_KIND])
    kernel = (beam_elastica if kind == KIND_ELASTICA
              else beam_stiffened if kind == KIND_STIFFENED else beam_quadratic)
    kernel(z0, path, hstep, sp, *arrays)
