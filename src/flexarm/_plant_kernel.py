"""Compiled right-hand sides of the plants and the fixed-step integrator between samples.

These mirror :meth:`flexarm.model.ArmModel.accelerations` (the readable reference) and
are tested against it.  ``sp`` packs the scalar parameters, see :func:`plant_arrays`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# indices into the scalar parameter array ``sp``
SP_JM, SP_K, SP_N, SP_I0, SP_CJ, SP_CM, SP_MS, SP_RIGID, SP_HH = range(9)
SP_SIZE = 9

# disturbance entry points
ENTRY_ACCELERATION, ENTRY_JOINT, ENTRY_MOTOR = 0, 1, 2


@njit(cache=True)
def disturbance_value(t, dp):
    """dp = [kind, amplitude, angular frequency, phase, offset]; kind 0 none, 1 sine."""
    if dp[0] == 0.0:
        return 0.0
    return dp[1] * np.sin(dp[2] * t + dp[3]) + dp[4]


@njit(cache=True)
def flexible_rhs(t, x, tau_m, sp, h, w2, mc, C, dp, entry, out):
    """dx/dt of the n-mode plant (see model.ArmModel for the equations)."""
    n = h.shape[0]
    nd = n + 2
    jm = sp[SP_JM]
    k = sp[SP_K]
    N = sp[SP_N]
    d = disturbance_value(t, dp)
    tau_j = 0.0
    if entry == ENTRY_MOTOR:
        tau_m = tau_m + d
    elif entry == ENTRY_JOINT:
        tau_j = d
    else:  # acceleration-level lumped uncertainty, matched through the motor
        tau_m = tau_m + sp[SP_MS] / N * d
    thm = x[0]
    thj = x[1]
    dthm = x[nd]
    dthj = x[nd + 1]
    delta = thm / N - thj
    ddelta = dthm / N - dthj
    f_gear = k * delta + sp[SP_CJ] * ddelta
    for i in range(nd):
        out[i] = x[nd + i]
    out[nd] = (tau_m - f_gear / N - sp[SP_CM] * dthm) / jm
    # link block: [[m11, h^T], [h, I]] [ddth; ddq] = [f1; f2]
    qCq = 0.0
    qCdq = 0.0
    hf2 = 0.0
    dth2 = dthj * dthj
    for i in range(n):
        cq = 0.0
        for j in range(n):
            cq += C[i, j] * x[2 + j]
        qCq += x[2 + i] * cq
        qCdq += cq * x[nd + 2 + i]
        f2 = dth2 * cq - w2[i] * x[2 + i] - mc[i] * x[nd + 2 + i]
        out[nd + 2 + i] = f2
        hf2 += h[i] * f2
    f1 = f_gear + tau_j - 2.0 * dthj * qCdq
    acc = (f1 - hf2) / (sp[SP_I0] + qCq - sp[SP_HH])
    out[nd + 1] = acc
    for i in range(n):
        out[nd + 2 + i] -= h[i] * acc


@njit(cache=True)
def rigid_rhs(t, x, tau_m, sp, h, w2, mc, C, dp, entry, out):
    """Slow (rigid) model, eq. 22, in the flexible state layout: theta_M = N theta_J, q = 0.

    ddtheta = N tau / (I_0 + N^2 J_M) (+ the disturbance at its entry point).
    """
    n = h.shape[0]
    nd = n + 2
    N = sp[SP_N]
    ms = sp[SP_MS]
    d = disturbance_value(t, dp)
    acc = N * tau_m / ms
    if entry == ENTRY_MOTOR:
        acc += N * d / ms
    elif entry == ENTRY_JOINT:
        acc += d / ms
    else:
        acc += d
    for i in range(2 * nd):
        out[i] = 0.0
    out[0] = N * x[nd + 1]
    out[1] = x[nd + 1]
    out[nd] = N * acc
    out[nd + 1] = acc


@njit(cache=True)
def rhs(t, x, tau_m, sp, h, w2, mc, C, dp, entry, out):
    if sp[SP_RIGID] != 0.0:
        rigid_rhs(t, x, tau_m, sp, h, w2, mc, C, dp, entry, out)
    else:
        flexible_rhs(t, x, tau_m, sp, h, w2, mc, C, dp, entry, out)


@njit(cache=True)
def rk4_steps(t, x, tau_m, hstep, nsteps, sp, h, w2, mc, C, dp, entry, work):
    """Advance x in place by ``nsteps`` classical RK4 steps of size ``hstep``.

    ``work`` is a (5, len(x)) scratch array.  The torque is held constant (ZOH).
    """
    ns = x.shape[0]
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    xt = work[4]
    for _ in range(nsteps):
        rhs(t, x, tau_m, sp, h, w2, mc, C, dp, entry, k1)
        for i in range(ns):
            xt[i] = x[i] + 0.5 * hstep * k1[i]
        rhs(t + 0.5 * hstep, xt, tau_m, sp, h, w2, mc, C, dp, entry, k2)
        for i in range(ns):
            xt[i] = x[i] + 0.5 * hstep * k2[i]
        rhs(t + 0.5 * hstep, xt, tau_m, sp, h, w2, mc, C, dp, entry, k3)
        for i in range(ns):
            xt[i] = x[i] + hstep * k3[i]
        rhs(t + hstep, xt, tau_m, sp, h, w2, mc, C, dp, entry, k4)
        for i in range(ns):
            x[i] += hstep / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        t += hstep
    return t
