"""The compiled sampled-data closed loop: sample, control, hold, integrate, record."""

from __future__ import annotations

import numpy as np
from numba import njit

from .. import _jit  # noqa: F401  (sets the cache folder before any @njit)
from ..arm.kernel import (
    CH_ACCELEROMETER,
    KIND_ELASTICA,
    KIND_STIFFENED,
    SP_KIND,
    SP_RIGID,
    rhs,
    rk4_elastica,
    rk4_quadratic,
    rk4_rigid,
    rk4_stiffened,
    tip_normal_acceleration,
)
from ..control.kernel import block_step, reference_value
from .etd_kernel import etd4_elastica, etd4_quadratic, etd4_stiffened

STATUS_OK, STATUS_DIVERGED = 0, -1


@njit(cache=True, inline="always")
def _measure(x, y, k, noise, quant):
    """y = x + noise[k], then the encoder angles (theta_M, theta_J) quantised."""
    for i in range(x.shape[0]):
        y[i] = x[i]
    if noise.shape[0] > 0:
        for i in range(x.shape[0]):
            y[i] += noise[k, i]
    for i in range(2):
        if quant[i] > 0.0:
            y[i] = np.round(y[i] / quant[i]) * quant[i]


@njit(cache=True, inline="always")
def _finite_and_bounded(x, bounds, N):
    """All states finite and within bounds[:ns]; gear deflection within bounds[ns]."""
    ns = x.shape[0]
    for i in range(ns):
        v = x[i]
        if not np.isfinite(v) or abs(v) > bounds[i]:
            return False
    return abs(x[0] / N - x[1]) <= bounds[ns]


@njit(cache=True, inline="always")
def _measure_rig(t, x, tau_held, k, noise, codes, steps, lin, ta, z, dx, sp, h, w2, mc, C, pm,
                 pphi, pD, pb, pS, em, et, er, ex, ez, wk, nm, dp, entry):
    """z = the rig's channels at t: linear rows (encoders, gauges) or the accelerometer
    (from dx/dt under the torque held over the sample before), plus noise[k], quantised."""
    ns = x.shape[0]
    need_dx = False
    for i in range(codes.shape[0]):
        if codes[i] == CH_ACCELEROMETER:
            need_dx = True
    if need_dx:
        rhs(t, x, tau_held, sp, h, w2, mc, C, pm, pphi, pD, pb, pS, em, et, er, ex, ez, wk, nm,
            dp, entry, dx)
    for i in range(codes.shape[0]):
        if codes[i] == CH_ACCELEROMETER:
            v = tip_normal_acceleration(x, dx, ta)
        else:
            v = 0.0
            for j in range(ns):
                v += lin[i, j] * x[j]
        if noise.shape[0] > 0:
            v += noise[k, i]
        if steps[i] > 0.0:
            v = np.round(v / steps[i]) * steps[i]
        z[i] = v


@njit(cache=True)
def closed_loop(x0, t0, Ts, n_samples, n_sub, rec_sub, sp, h, w2, mc, C, pm, pphi, pD, pb,
                pS, em, et, er, ex, ez, wk, nm, dp, entry, method, etd, cp, cs, kf, aq, ctab,
                grid, rules, centres, half_width, rp, rtab, noise, quant, codes, steps, lin,
                ta, Ac, Bc, Bw, Cc, Dc, xc, tff, zref, xref, taumax, delay, bounds, out_t,
                out_x, out_tau, out_ref, out_z, x_last):
    """Run ``n_samples`` controller periods; record every ``rec_sub`` substeps.

    The plant is integrated between samples by RK4 (``method`` 0) or ETDRK4 (1, with the
    matrices ``etd`` of :func:`flexarm.sim.integrator.etd_matrices` for the substep).

    Per sample: measure (the ideal full state when ``codes`` is empty, else the rig's
    channels), control (:func:`flexarm.control.kernel.block_step`), hold the torque (one
    sample late with ``delay``), integrate.  ``out_z`` (rows: samples) records the
    measurements when it has rows.  Returns (status, number of records, index of the
    offending sample).
    """
    ns = x0.shape[0]
    x = x0.copy()
    rig = codes.shape[0] > 0
    nz = codes.shape[0] if rig else ns
    y = np.empty(ns)
    z = np.empty(nz)
    dx = np.empty(ns)
    bwork = np.empty(nz + Cc.shape[0] + xc.shape[0] + ns)
    work = np.empty((5, ns))
    nw = np.empty((4, ns // 2))
    ref = np.zeros(3)
    hstep = Ts / n_sub
    nrec = 0
    t = t0
    sub_count = 0
    rigid = sp[SP_RIGID] != 0.0
    kind = sp[SP_KIND]
    exponential = method == 1
    held = 0.0       # the torque on the plant over the sample before
    pending = 0.0    # with a delay: computed last sample, applied this one
    for k in range(n_samples):
        t = t0 + k * Ts
        reference_value(t, rp, rtab, ref)
        if rig:
            _measure_rig(t, x, held, k, noise, codes, steps, lin, ta, z, dx, sp, h, w2, mc,
                         C, pm, pphi, pD, pb, pS, em, et, er, ex, ez, wk, nm, dp, entry)
            for i in range(ns):
                y[i] = np.nan   # a law must not read the state behind the rig's sensors
        else:
            _measure(x, y, k, noise, quant)
            for i in range(ns):
                z[i] = y[i]
        if out_z.shape[0] > k:
            for i in range(nz):
                out_z[k, i] = z[i]
        tau_c = block_step(t, k, z, y, ref[0], ref[1], ref[2], cp, cs, kf, aq, ctab, grid,
                           rules, centres, half_width, Ac, Bc, Bw, Cc, Dc, xc, tff, zref,
                           xref, taumax, bwork)
        if delay:
            tau = pending
            pending = tau_c
        else:
            tau = tau_c
        held = tau
        done = 0
        while done < n_sub:
            if sub_count % rec_sub == 0 and nrec < out_t.shape[0]:
                tr = t + done * hstep
                out_t[nrec] = tr
                for i in range(ns):
                    out_x[nrec, i] = x[i]
                out_tau[nrec] = tau
                if done == 0:
                    out_ref[nrec, 0] = ref[0]
                    out_ref[nrec, 1] = ref[1]
                    out_ref[nrec, 2] = ref[2]
                else:
                    reference_value(tr, rp, rtab, out_ref[nrec])
                nrec += 1
            steps_ = rec_sub - (sub_count % rec_sub)
            if steps_ > n_sub - done:
                steps_ = n_sub - done
            # the plant kinds dispatched here rather than through rk4_steps: every layer
            # of compiled calls re-optimises and re-emits the linked RK4 bodies (~1.5 s)
            ts = t + done * hstep
            if rigid:
                rk4_rigid(ts, x, tau, hstep, steps_, sp, h, w2, mc, C, pm, pphi, pD, pb, pS,
                          em, et, er, ex, ez, wk, nm, dp, entry, work)
            elif exponential:
                if kind == KIND_ELASTICA:
                    etd4_elastica(ts, x, tau, hstep, steps_, sp, h, w2, mc, C, pm, pphi, pD,
                                  pb, pS, em, et, er, ex, ez, wk, nm, dp, entry, etd, work, nw)
                elif kind == KIND_STIFFENED:
                    etd4_stiffened(ts, x, tau, hstep, steps_, sp, h, w2, mc, C, pm, pphi, pD,
                                   pb, pS, em, et, er, ex, ez, wk, nm, dp, entry, etd, work,
                                   nw)
                else:
                    etd4_quadratic(ts, x, tau, hstep, steps_, sp, h, w2, mc, C, pm, pphi, pD,
                                   pb, pS, em, et, er, ex, ez, wk, nm, dp, entry, etd, work,
                                   nw)
            elif kind == KIND_ELASTICA:
                rk4_elastica(ts, x, tau, hstep, steps_, sp, h, w2, mc, C, pm, pphi, pD, pb,
                             pS, em, et, er, ex, ez, wk, nm, dp, entry, work)
            elif kind == KIND_STIFFENED:
                rk4_stiffened(ts, x, tau, hstep, steps_, sp, h, w2, mc, C, pm, pphi, pD, pb,
                              pS, em, et, er, ex, ez, wk, nm, dp, entry, work)
            else:
                rk4_quadratic(ts, x, tau, hstep, steps_, sp, h, w2, mc, C, pm, pphi, pD, pb,
                              pS, em, et, er, ex, ez, wk, nm, dp, entry, work)
            done += steps_
            sub_count += steps_
        if not _finite_and_bounded(x, bounds, sp[2]):
            for i in range(ns):
                x_last[i] = x[i]
            return STATUS_DIVERGED, nrec, k
    # final state
    if sub_count % rec_sub == 0 and nrec < out_t.shape[0]:
        tr = t0 + n_samples * Ts
        out_t[nrec] = tr
        for i in range(ns):
            out_x[nrec, i] = x[i]
        out_tau[nrec] = out_tau[nrec - 1] if nrec > 0 else 0.0
        reference_value(tr, rp, rtab, out_ref[nrec])
        nrec += 1
    for i in range(ns):
        x_last[i] = x[i]
    return STATUS_OK, nrec, n_samples
