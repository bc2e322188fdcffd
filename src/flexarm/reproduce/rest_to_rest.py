"""Section 5: the re-tuned composite against its slow law alone on a rest-to-rest move."""

from __future__ import annotations

import numpy as np

from ..arm import ArmModel
from ..control import Quintic, design_flexible
from ..io.plotting import plot_run
from ..sim import FlexiblePlant, run_metrics, simulate
from .common import PAPER
from .common import fmt as _fmt

__all__ = ["rest_to_rest_section"]


def _rest_to_rest_runs(model, d, ref, label, out, settings, runs):
    rows = {}
    for key, fast in (("composite", True), ("slow_only", False)):
        if fast and not d.stable:
            continue
        c = d.composite(model, ref, fast)
        res = simulate(FlexiblePlant(model), c, 4.0)
        m = run_metrics(res, 1.0, ref)
        r2r = m.get("rest_to_rest", {})
        runs.setdefault("rest_to_rest", []).append(
            (f"{key.replace('_', ' ')}, {label.replace('_', ' ')}", res,
             r2r.get("residual_tip_mm")))
        rows[key] = {**r2r, "status": m["status"], "message": m["message"],
                     "max_abs_tip_mm": m.get("max_abs_tip_mm"),
                     "torque_tv_per_s": m.get("torque_tv_per_s")}
        settings.setdefault("rest_to_rest", {}).setdefault(label, {})[key] = c.settings()
        if out is not None and res.t.size > 1:
            plot_run(res, out / f"rest_to_rest_{key}.png", f"rest-to-rest, {key}")
    comp, slow = rows.get("composite", {}), rows["slow_only"]
    db = None
    if comp.get("residual_tip_mm") and slow.get("residual_tip_mm"):
        db = float(20 * np.log10(slow["residual_tip_mm"] / comp["residual_tip_mm"]))
    rows["reduction_dB"] = db
    return rows


def rest_to_rest_section(out, lines, metrics, settings, d, runs):
    """Composite against the same slow law alone on a 1 rad / 1 s quintic (no disturbance)."""
    model = ArmModel(n_modes=PAPER["n_modes"])
    ref = Quintic(0.0, 1.0, 0.0, 1.0)
    rows = _rest_to_rest_runs(model, d, ref, "paper_switching", out, settings, runs)
    # the same design with a boundary layer on the switching term: is the fast loop needed
    # once the slow law itself is smooth?
    smooth = design_flexible(model, d.sample_time, d.separation, d.rho, d.disturbance_bound,
                             d.xi, d.Q, boundary_layer=d.rho / d.s_gain)
    srows = _rest_to_rest_runs(model, smooth, ref, "boundary_layer", None, settings, runs)
    metrics["rest_to_rest"] = {**rows, "boundary_layer": {**srows, "phi": smooth.boundary_layer,
                                                          "R": smooth.R}}
    db = rows["reduction_dB"]
    lines += ["## 5. Rest-to-rest move on the full plant", "",
              "1 rad in 1 s (quintic), no disturbance, 4 s run, the re-tuned design of section 4 "
              "against the same slow law without the fast LQR. Window: from 0.5 s after the move "
              "to the end of the run. Settling: within 2% of the move and of L.", "",
              "| slow law | controller | residual tip [mm] | hub error [deg] | settling [s] | "
              "torque TV [N m/s] |", "|---|---|---|---|---|---|"]
    for law, rr in (("fuzzy SMC, sgn (paper)", rows),
                    (f"fuzzy SMC, boundary layer {smooth.boundary_layer:.3g}", srows)):
        for name in ("composite", "slow_only"):
            r = rr.get(name, {})
            lines.append(f"| {law} | {name.replace('_', ' ')} | "
                         f"{_fmt(r.get('residual_tip_mm'))} | {_fmt(r.get('hub_error_deg'))} | "
                         f"{r.get('settling_time_s')} | {_fmt(r.get('torque_tv_per_s'))} |")
    lines += ["", f"Residual vibration reduction by the fast LQR: {_fmt(db, '.1f')} dB with the "
              f"paper's switching law, {_fmt(srows['reduction_dB'], '.1f')} dB with the "
              "boundary-layer law.", "",
              "Reading: with the paper's pure sgn the slow law alone leaves the first flexible "
              "mode almost undamped (its decay over a longer run is in "
              "`docs/flexible-design-notes.md`); the fast LQR damps it within a second of the "
              "window's start. The composite torque "
              "then alternates at the sample rate (its torque TV): the relay's sample-to-sample "
              "switching passes through the fast gain. With a boundary layer the slow law is "
              "smooth, its hub loop alone already damps the beam, and the fast LQR designed on "
              "the frozen-slow fast subsystem adds nothing: that fast model ignores the slow "
              "loop that holds the hub (`docs/flexible-design-notes.md`).", "",
              "![composite](rest_to_rest_composite.png)", "![slow](rest_to_rest_slow_only.png)",
              ""]
