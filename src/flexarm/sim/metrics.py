"""Performance metrics of a closed-loop run (what ``metrics.json`` reports).

Units are in the key names: ``_deg``, ``_mm``, ``_Nm``, ``_s``.  Errors are counted
after a settling window (default 1 s) so that the initial transient does not dominate.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from .result import SimulationResult

__all__ = ["tracking_metrics", "rest_to_rest_metrics", "run_metrics"]


def _finite(v):
    v = float(v)
    return v if math.isfinite(v) else None


def tracking_metrics(res: SimulationResult, settle_time: float = 1.0) -> dict:
    """Tracking error, torque, chattering index, tip deflection and control energy."""
    t = res.t
    w = t >= min(settle_time, t[-1])
    e = np.degrees(res.error[w]) if res.has_reference else np.zeros(int(w.sum()))
    tau = res.tau[w]
    tip = res.u_tip[w] * 1e3
    span = t[w][-1] - t[w][0] if w.sum() > 1 else 0.0
    # the torque is held between samples: its total variation is the sum of jumps
    tv = float(np.abs(np.diff(tau)).sum()) / span if span > 0 else 0.0
    dthm = res.y[:, res.model.layout.dtheta_M]
    out = {
        "settle_time_s": settle_time,
        "max_abs_error_deg": _finite(np.abs(e).max()) if e.size else None,
        "rms_error_deg": _finite(np.sqrt(np.mean(e**2))) if e.size else None,
        "max_abs_torque_Nm": _finite(np.abs(res.tau).max()),
        "torque_tv_per_s": _finite(tv),
        "max_abs_tip_mm": _finite(np.abs(tip).max()),
        "rms_tip_mm": _finite(np.sqrt(np.mean(tip**2))),
        "control_effort_N2m2s": _finite(np.trapezoid(res.tau**2, t)),
        "actuator_work_J": _finite(np.trapezoid(np.abs(res.tau * dthm), t)),
    }
    if not res.has_reference:
        out["max_abs_error_deg"] = None
        out["rms_error_deg"] = None
    return out


def rest_to_rest_metrics(res: SimulationResult, move_end: float, move_size: float,
                         residual_delay: float = 0.5, band: float = 0.02) -> dict:
    """Residual vibration and hub error after a rest-to-rest move.

    The window runs from ``move_end + residual_delay`` to the end of the run; it must be
    at least 2 s long.  Settling time: from the end of the move until |e| stays within
    ``band`` (fraction) of the move and the tip within the same fraction of L.
    """
    t = res.t
    start = move_end + residual_delay
    w = t >= start
    window = float(t[-1] - start)
    e = np.degrees(res.error)
    tip = res.u_tip * 1e3
    tol_e = band * abs(np.degrees(move_size))
    tol_tip = band * res.model.params.length * 1e3
    outside = (np.abs(e) > tol_e) | (np.abs(tip) > tol_tip)
    after = t >= move_end
    idx = np.nonzero(outside & after)[0]
    if idx.size == 0:
        settle = 0.0
    elif idx[-1] == len(t) - 1:
        settle = None
    else:
        settle = float(t[idx[-1] + 1] - move_end)
    return {
        "window_s": [start, float(t[-1])],
        "window_ok": window >= 2.0 - 1e-9,
        "residual_tip_mm": _finite(np.abs(tip[w]).max()) if w.any() else None,
        "hub_error_deg": _finite(np.abs(e[w]).max()) if w.any() else None,
        "settling_time_s": settle,
        "settling_band": band,
    }


def _move_windows(res: SimulationResult, times, residual_delay: float) -> list:
    """Per move of a sequence: its residual tip (mm) and hub error (deg) from
    ``residual_delay`` after its end to the next move's start (None where the hold is
    shorter than that)."""
    e = np.degrees(np.abs(res.error))
    tip = np.abs(res.u_tip) * 1e3
    out = []
    for i, (_, t_end) in enumerate(times):
        t_next = times[i + 1][0] if i + 1 < len(times) else res.t[-1] + 1.0
        w = (res.t >= t_end + residual_delay - 1e-12) & (res.t < t_next - 1e-12)
        out.append({"t_end_s": float(t_end),
                    "residual_tip_mm": _finite(tip[w].max()) if w.any() else None,
                    "hub_error_deg": _finite(e[w].max()) if w.any() else None})
    return out


def tip_vibration(res: SimulationResult, reference, settle_time: float = 1.0) -> dict:
    """Tip vibration on a periodic task: the tip deflection minus the plant's own periodic
    forced deflection under exact hub tracking, max over t >= settle_time, mm.

    The reference's acceleration forces a deflection on any controller that tracks the
    hub (about 16 cm on the paper's sine): that part is physics, not vibration.  The
    forced deflection is the beam's periodic orbit under the exact reference
    (:func:`flexarm.control.feedforward.periodic_orbit`) of the plant's own model.  Where
    the undamped plant has no such orbit (an internal resonance) the metric is None and
    ``tip_vibration_note`` says why.
    """
    from ..errors import DesignError

    dt = float(np.median(np.diff(res.t)))
    model = res.model
    # a run whose payload changed (flexarm.arm.capture): each stretch against the orbit of
    # the payload the plant then had
    stretches = [(-np.inf, model.params)]
    for e in res.info.get("events", ()):
        stretches.append((e["time"], model.params.replace(tip_mass=e["tip_mass_kg"][1],
                                                          tip_inertia=e["tip_inertia_kg_m2"][1])))
    w = res.t >= min(settle_time, res.t[-1])
    along = np.empty(int(w.sum()))
    t_w = res.t[w]
    peak = 0.0
    for i, (t_a, params) in enumerate(stretches):
        t_b = stretches[i + 1][0] if i + 1 < len(stretches) else np.inf
        sel = (t_w >= t_a) & (t_w < t_b)
        if not sel.any():
            continue            # a stretch before the window: its orbit is not needed
        try:
            key = (params, model.n_modes, model.nonlinearity, reference, dt)
            hash(key)
        except TypeError:
            key = None
        try:
            forced, grid, t0, T = (_forced_cached(*key) if key is not None else
                                   _forced(model.with_params(tip_mass=params.tip_mass,
                                                             tip_inertia=params.tip_inertia),
                                           reference, dt))
        except DesignError as exc:
            return {"tip_vibration_mm": None, "tip_vibration_note": str(exc)}
        peak = max(peak, float(np.abs(forced).max()))
        phase = np.mod(t_w[sel] - t0, T)
        if grid is None:
            # the record step divides the period: the orbit is tabulated at the samples
            along[sel] = forced[np.round(phase / dt).astype(int) % forced.size]
        else:
            # it does not: the orbit on its own grid, interpolated periodically (cubic)
            along[sel] = grid(phase)
    vib = np.abs(res.u_tip[w] - along) * 1e3
    return {"tip_vibration_mm": _finite(vib.max()) if vib.size else None,
            "forced_tip_mm": _finite(peak * 1e3)}


def _forced(model, reference, dt):
    """The forced tip deflection over one period of the plant's orbit: (values, None, the
    orbit's t0, period) at the record step dt where dt divides the period, else on a grid
    of about that step, with its periodic cubic interpolant in place of None (the hub
    sines a user brings need not have a period of whole samples)."""
    from scipy.interpolate import CubicSpline

    from ..control import feedforward as ff

    orbit = ff.periodic_orbit(model, reference)
    T = orbit.period
    per = max(round(T / dt), 8)
    exact = abs(per * dt - T) <= 1e-9 * T
    beam = ff.HubDrivenBeam(model)
    sub = max(1, math.ceil(beam.step_for(T)[0] / per))
    run = beam.run(orbit.path, orbit.t0, orbit.t0 + T, orbit.z0, steps=per * sub)
    n, nd = model.n_modes, model.n_modes + 2
    X = np.zeros((per, 2 * nd))
    hub = orbit.path.jet(run.t[:-1:sub], 1)
    X[:, 1], X[:, nd + 1] = hub[0], hub[1]
    X[:, 2:nd], X[:, nd + 2:] = run.z[:-1:sub, :n], run.z[:-1:sub, n:]
    tip = model.tip_deflection(X)
    if exact:
        return tip, None, orbit.t0, T
    knots = np.linspace(0.0, T, per + 1)
    return tip, CubicSpline(knots, np.append(tip, tip[0]), bc_type="periodic"), orbit.t0, T


@functools.lru_cache(maxsize=8)
def _forced_cached(params, n_modes, nonlinearity, reference, dt):
    """:func:`_forced` of one plant model and reference, computed once per process (the
    runs of one plant on one sine share it; the array is not to be written)."""
    from ..arm import ArmModel

    forced, grid, t0, T = _forced(ArmModel(params, n_modes, nonlinearity), reference, dt)
    forced.setflags(write=False)
    return forced, grid, t0, T


def run_metrics(res: SimulationResult, settle_time: float = 1.0, reference=None,
                residual_delay: float = 0.5, band: float = 0.02,
                with_tip_vibration: bool = False) -> dict:
    """All metrics of one run, with its status.

    A rest-to-rest reference adds ``rest_to_rest`` (and its ``residual_tip_mm`` and
    ``hub_error_deg`` at the top level; a sequence's worst over its moves, each move's in
    ``rest_to_rest["moves"]``); a planned move's reference (the rig controller's) adds
    ``tip_deviation_mm``, the tip against the planned deflection for t >= settle_time;
    with ``with_tip_vibration``, a periodic reference
    on the flexible plant adds :func:`tip_vibration` (it computes the plant's periodic
    orbit: about 0.4 s at n = 2).
    """
    out = {"status": "ok" if res.success else "diverged", "message": res.message}
    if res.t.size < 2:
        return out
    out.update(tracking_metrics(res, settle_time))
    move_end = getattr(reference, "move_end", None)
    if move_end is not None:
        r2r = rest_to_rest_metrics(res, move_end, reference.end - reference.start,
                                   residual_delay, band)
        out["rest_to_rest"] = r2r
        out["residual_tip_mm"] = r2r["residual_tip_mm"]
        out["hub_error_deg"] = r2r["hub_error_deg"]
        planned = getattr(reference, "planned_tip", None)
        if planned is not None and res.plant == "flexible":
            # the tip against the beam's planned deflection, from the settle time on
            k = np.clip(np.round(res.t / reference.planned_dt).astype(int), 0,
                        planned.size - 1)
            w = res.t >= settle_time
            dev = np.abs(res.u_tip - planned[k])[w] * 1e3
            out["tip_deviation_mm"] = _finite(dev.max()) if dev.size else None
        times = getattr(reference, "move_times", None)
        if times:
            # a sequence: the residual after each move too, up to the next one's start
            moves = _move_windows(res, times, residual_delay)
            r2r["moves"] = moves
            for k in ("residual_tip_mm", "hub_error_deg"):
                vals = [m[k] for m in moves if m[k] is not None] + [out[k]]
                vals = [v for v in vals if v is not None]
                out[k] = max(vals) if vals else None
    elif with_tip_vibration and res.success and res.plant == "flexible":
        # a sine, or a planned path that joins one (the rig's start from rest)
        sine = reference if type(reference).__name__ == "Sine" else getattr(
            reference, "sine", None)
        if sine is not None:
            out.update(tip_vibration(res, sine, settle_time))
    if not res.success:
        for k in ("max_abs_error_deg", "rms_error_deg"):
            out[k] = None
    return out
