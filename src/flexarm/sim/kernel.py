"""The compiled sampled-data closed loop: sample, control, hold, integrate, record."""

from __future__ import annotations

import numpy as np
from numba import njit

from .. import _jit  # noqa: F401  (sets the cache folder before any @njit)
from ..arm.kernel import (
    CH_ACCELEROMETER,
    KIND_ELASTICA,
    KIND_STIFFENED,
    METHOD_ETD4,
    METHOD_ETD4_KEEP,
    SP_KIND,
    SP_RIGID,
    WORK_ROWS,
    steps_elastica,
    steps_quadratic,
    steps_rigid,
    steps_stiffened,
    tip_normal_acceleration,
)
from ..control.kernel import block_step, reference_value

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
def _measure_rig(x, dx, k, kg, noise, codes, chan, lin, ta, z):
    """z = the rig's channels: linear rows (encoders, gauges) or the accelerometer (from
    dx/dt at the sample instant, under the torque held over the sample before), plus
    noise[k] (which carries the injected dropouts and outliers), clipped at the injected
    saturation ``chan[1]`` and quantised at ``chan[0]``; from sample ``chan[2]`` (>= 0) a
    stuck channel keeps its last value (:meth:`flexarm.arm.SensorSet.kernel`).  ``k``
    indexes this chunk's noise, ``kg`` is the run's sample index."""
    ns = x.shape[0]
    for i in range(codes.shape[0]):
        if chan[2, i] >= 0.0 and kg >= chan[2, i]:
            continue
        if codes[i] == CH_ACCELEROMETER:
            v = tip_normal_acceleration(x, dx, ta)
        else:
            v = 0.0
            for j in range(ns):
                v += lin[i, j] * x[j]
        if noise.shape[0] > 0:
            v += noise[k, i]
        if v > chan[1, i]:
            v = chan[1, i]
        elif v < -chan[1, i]:
            v = -chan[1, i]
        if chan[0, i] > 0.0:
            v = np.round(v / chan[0, i]) * chan[0, i]
        z[i] = v


@njit(cache=True)
def closed_loop(x0, t0, Ts, n_samples, n_sub, rec_sub, sp, h, w2, mc, C, pm, pphi, pD, pb,
                pS, em, et, er, ex, ez, wk, nm, dp, entry, method, etd, cp, cs, kf, aq, ctab,
                grid, rules, centres, half_width, rp, rtab, noise, quant, codes, chan, lin,
                ta, Ac, Bc, Bw, Cc, Dc, xc, tff, zref, xref, taumax, gate, gpar, Pz, gs, st,
                delay, bounds, out_t, out_x, out_tau, out_ref, out_z, x_last, k0, last,
                carry, dx_carry, z_every):
    """Run ``n_samples`` controller periods, samples ``k0`` to ``k0 + n_samples - 1`` of
    a run that starts at ``t0``; record every ``rec_sub`` substeps.

    A run goes in chunks (:func:`flexarm.sim.loop.simulate`): ``carry`` (the torque
    held, the one pending with a delay, the last measurement) and ``dx_carry`` (dx/dt at
    the chunk's end, for the accelerometer's next reading) pass the loop's state on, so
    that a run in chunks is the run in one, bit for bit; the outputs, ``noise`` and
    ``out_z`` are this chunk's rows, and only the ``last`` chunk records the final state.

    The plant is integrated between samples by RK4 (``method`` 0) or ETDRK4 (1; ``etd``,
    (7, ns, ns), is the scratch its stepper fills with the matrices of the linear part
    frozen at each sample, :func:`flexarm.arm.kernel.etd_freeze`).

    Per sample: measure (the ideal full state when ``codes`` is empty, else the rig's
    channels), control (:func:`flexarm.control.kernel.block_step`), hold the torque (one
    sample late with ``delay``), integrate.  ``out_z`` records the measurement of every
    ``z_every``-th sample (a chunk starts on one) when it has rows.  Returns (status,
    number of records, index of the offending sample in the chunk).
    """
    ns = x0.shape[0]
    x = x0.copy()
    rig = codes.shape[0] > 0
    need_dx = False
    for i in range(codes.shape[0]):
        need_dx = need_dx or codes[i] == CH_ACCELEROMETER
    nz = codes.shape[0] if rig else ns
    y = np.empty(ns)
    z = np.zeros(nz)
    for i in range(nz):
        z[i] = carry[2 + i]      # a stuck channel repeats the last chunk's reading
    bwork = np.empty(nz + Cc.shape[0] + xc.shape[0] + ns)
    work = np.empty((WORK_ROWS, ns))
    nw = np.empty((4, ns // 2))
    ref = np.zeros(3)
    hstep = Ts / n_sub
    nrec = 0
    t = t0
    sub_count = 0
    rigid = sp[SP_RIGID] != 0.0
    kind = sp[SP_KIND]
    tau = carry[0]       # the torque on the plant over the sample before
    pending = carry[1]   # with a delay: computed last sample, applied this one
    # With an accelerometer the stepper also returns dx/dt at the end of each sample, in
    # work[0], for the next measurement; k = -1 computes it for the run's first one (zero
    # steps, no torque yet), through the same call site (see below); a later chunk
    # starts from the last one's.
    k = -1 if (need_dx and k0 == 0) else 0
    if need_dx and k0 > 0:
        for i in range(ns):
            work[0, i] = dx_carry[i]
    while k < n_samples:
        t = t0 + (k0 + k) * Ts if k >= 0 else t0
        n_this = 0
        if k >= 0:
            n_this = n_sub
            reference_value(t, rp, rtab, ref)
            if rig:
                _measure_rig(x, work[0], k, k0 + k, noise, codes, chan, lin, ta, z)
                for i in range(ns):
                    y[i] = np.nan   # a law must not read the state behind the rig's sensors
            else:
                _measure(x, y, k, noise, quant)
                for i in range(ns):
                    z[i] = y[i]
            if k % z_every == 0 and out_z.shape[0] > k // z_every:
                for i in range(nz):
                    out_z[k // z_every, i] = z[i]
            tau_c = block_step(t, k0 + k, z, y, ref[0], ref[1], ref[2], cp, cs, kf, aq, ctab,
                               grid,
                               rules, centres, half_width, Ac, Bc, Bw, Cc, Dc, xc, tff, zref,
                               xref, taumax, gate, gpar, Pz, gs, st, bwork)
            if delay:
                tau = pending
                pending = tau_c
            else:
                tau = tau_c
        done = 0
        while True:
            if done < n_this and sub_count % rec_sub == 0 and nrec < out_t.shape[0]:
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
            if steps_ > n_this - done:
                steps_ = n_this - done
            # The stepper of the plant's kind (flexarm.arm.kernel.steps_*), dispatched here
            # rather than through flexarm.arm.kernel.steps: every layer of compiled calls
            # re-optimises and re-emits the linked bodies (~1.5 s).  This is each stepper's
            # only call site: LLVM inlines a stepper at every call site, and a second one
            # (for the accelerometer's dx/dt) doubled the loop's compile time (12.8 to 26 s);
            # with ``end`` the stepper returns that dx/dt too.
            ts = t + done * hstep
            end = need_dx and done + steps_ == n_this
            # ETD4's linear part is frozen once per sample, not at each record instant
            mth = METHOD_ETD4_KEEP if (method == METHOD_ETD4 and done > 0) else method
            if rigid:
                steps_rigid(ts, x, tau, hstep, steps_, end, mth, sp, h, w2, mc, C, pm, pphi,
                            pD, pb, pS, em, et, er, ex, ez, wk, nm, dp, entry, etd, work, nw)
            elif kind == KIND_ELASTICA:
                steps_elastica(ts, x, tau, hstep, steps_, end, mth, sp, h, w2, mc, C, pm,
                               pphi, pD, pb, pS, em, et, er, ex, ez, wk, nm, dp, entry, etd,
                               work, nw)
            elif kind == KIND_STIFFENED:
                steps_stiffened(ts, x, tau, hstep, steps_, end, mth, sp, h, w2, mc, C, pm,
                                pphi, pD, pb, pS, em, et, er, ex, ez, wk, nm, dp, entry, etd,
                                work, nw)
            else:
                steps_quadratic(ts, x, tau, hstep, steps_, end, mth, sp, h, w2, mc, C, pm,
                                pphi, pD, pb, pS, em, et, er, ex, ez, wk, nm, dp, entry, etd,
                                work, nw)
            done += steps_
            sub_count += steps_
            if done >= n_this:
                break
        if k >= 0 and not _finite_and_bounded(x, bounds, sp[2]):
            for i in range(ns):
                x_last[i] = x[i]
            return STATUS_DIVERGED, nrec, k
        k += 1
    carry[0] = tau
    carry[1] = pending
    for i in range(nz):
        carry[2 + i] = z[i]
    if need_dx:
        for i in range(ns):
            dx_carry[i] = work[0, i]
    # final state
    if last and sub_count % rec_sub == 0 and nrec < out_t.shape[0]:
        tr = t0 + (k0 + n_samples) * Ts
        out_t[nrec] = tr
        for i in range(ns):
            out_x[nrec, i] = x[i]
        out_tau[nrec] = out_tau[nrec - 1] if nrec > 0 else 0.0
        reference_value(tr, rp, rtab, out_ref[nrec])
        nrec += 1
    for i in range(ns):
        x_last[i] = x[i]
    return STATUS_OK, nrec, n_samples
