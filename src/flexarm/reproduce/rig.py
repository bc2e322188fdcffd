"""Section 6: the paper's task on the rig (issue 12, ``docs/rig.md``).

The paper's two tasks, the sine 2 sin(2 pi t) from rest and a 1 rad rest-to-rest move in
1 s, with E(t) = 20 sin t and |tau| <= 1.91 N m, on the full plant of the default model
(n = 2), for four controllers:

* the paper's composite design (section 3's run, reading the state);
* the re-tuned composite of ``design_flexible`` (section 4's run for the sine, reading
  the state: an idealisation, no rig measures the modal coordinates);
* the composite on the rig's sensors: the same fuzzy SMC + fast LQR structure on a
  Kalman filter's estimate, with the model-based feedforward (``design_rig``,
  ``feedback="composite"``);
* the feedforward with an LQG on the same estimate (``feedback="lqg"``; a move's path
  planned on the closed loop, ``flexarm.sim.closed_loop_plan.rig_controller``);
* the new design: for the sine the feedforward with the hub servo and its plug-in
  internal model (``feedback="servo"``), for the move the LQG above.

The rig controllers are designed on the nominal model by ``flexarm.control.rig``'s rules
and measure with ``SensorSet.rig()`` (default resolution and noise, seed 0).  Then the new
design off the nominal payload: plants of 0.15-0.25 kg, the controller unchanged.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..arm import ArmModel, SensorSet
from ..control import Quintic, Sine
from ..control.rig import RigRules, RigTask
from ..io.plotting import plot_compare
from ..sim import Disturbance, FlexiblePlant, run_metrics, simulate
from ..sim.closed_loop_plan import rig_controller
from .common import PAPER
from .common import fmt as _fmt
from .flexible import paper_design_on

__all__ = ["rig_section", "RIG_ROWS", "NEW_FEEDBACK", "R2R_DURATION"]

#: the table's rows: key, label, what the controller reads
RIG_ROWS = (("paper_design", "paper design (fuzzy SMC + LQR)", "state (ideal)"),
            ("retuned_composite", "re-tuned composite (`design_flexible`)", "state (ideal)"),
            ("rig_composite", "composite with estimator and feedforward", "rig sensors"),
            ("rig_lqg", "feedforward + LQG", "rig sensors"),
            ("new_design", "new design: feedforward + hub servo with internal model (sine), "
             "+ LQG (move)", "rig sensors"))

#: the new design's feedback per task
NEW_FEEDBACK = {"sine": "servo", "rest_to_rest": "lqg"}

#: rest-to-rest run length, s: the move (1 s), then the residual window from 1.5 s
R2R_DURATION = 3.5

#: the plants' payloads of the off-nominal table (kg): issue 12's range, its quarter points
PAYLOADS = (0.15, 0.175, 0.2, 0.225, 0.25)

#: the metrics kept per row and task
_KEEP = {"sine": ("status", "message", "max_abs_error_deg", "tip_vibration_mm",
                  "max_abs_tip_mm", "max_abs_torque_Nm", "torque_tv_per_s"),
         "rest_to_rest": ("status", "message", "residual_tip_mm", "hub_error_deg",
                          "max_abs_error_deg", "max_abs_torque_Nm", "torque_tv_per_s")}


def _toml_safe(v):
    """A design's info as TOML can hold it: numbers, strings, flat lists, tables."""
    if isinstance(v, dict):
        return {str(k): s for k, x in v.items() if (s := _toml_safe(x)) is not None}
    if isinstance(v, (bool, int, float, str)):
        return v if not isinstance(v, float) or np.isfinite(v) else str(v)
    if isinstance(v, (np.integer, np.floating)):
        return _toml_safe(v.item())
    if isinstance(v, (list, tuple, np.ndarray)):
        items = [_toml_safe(x) for x in np.asarray(v, dtype=object).ravel().tolist()]
        return items if items and all(isinstance(x, (int, float, str)) for x in items) \
            and len({type(x) for x in items}) == 1 else None
    return None


def _row(m, kind, reads):
    out = {k: m.get(k) for k in _KEEP[kind]}
    out["reads"] = reads
    return out


def _sensor_settings(sensors):
    """The [sensors] table of a scenario with these channels."""
    def spec(c):
        out = {"noise_std": c.noise_std}
        if c.kind.endswith("_encoder"):
            out["counts_per_rev"] = c.counts_per_rev
        if c.kind == "strain_gauge":
            out["position"] = c.position
        return out
    return {"channels": [c.kind for c in sensors.channels],
            **{c.kind: spec(c) for c in sensors.channels},
            "delay": sensors.delay, "seed": sensors.seed}


_TASK_FIELDS = {"sine": ("kind", "duration", "amplitude", "frequency"),
                "rest_to_rest": ("kind", "duration", "start", "end", "t0", "move_duration")}


def _rig_runs(model, sensors, task, rules, dist, kind):
    """The rig designs on one task: {key: (result, metrics row, info, controller)}; the
    new design is the LQG's own run where its feedback is the LQG."""
    out = {}
    feedbacks = {"rig_composite": "composite", "rig_lqg": "lqg"}
    if NEW_FEEDBACK[kind] != "lqg":
        feedbacks["new_design"] = NEW_FEEDBACK[kind]
    for key, feedback in feedbacks.items():
        ctrl, info = rig_controller(model, sensors, task, rules, feedback)
        res = simulate(FlexiblePlant(model), ctrl, task.duration, dist)
        m = run_metrics(res, 1.0, ctrl.reference, with_tip_vibration=kind == "sine")
        out[key] = (res, _row(m, kind, "rig sensors"), info, ctrl)
    out.setdefault("new_design", out["rig_lqg"])
    return out


def _payload_runs(model, sensors, tasks, rules, new, lqg_sine, dist, nominal):
    """The new design (``new``: its sine and move controllers) and the LQG's sine
    (``lqg_sine``), their model kept at the nominal payload, on plants of each of
    :data:`PAYLOADS`: the sine's hub error, and the move's residual tip and hub error with
    the closed-loop plan (the default) and the open-loop one.  {key: [value per payload]}.
    ``nominal``: the metrics rows already run on the nominal plant, per key, reused."""
    move = tasks["rest_to_rest"]
    ctrls = {"sine": new["sine"], "sine_lqg": lqg_sine,
             "move_closed_loop": new["rest_to_rest"],
             "move_open_loop": rig_controller(model, sensors, move, rules,
                                              plan="open_loop")[0]}
    out: dict = {"tip_mass_kg": list(PAYLOADS)}
    for mass in PAYLOADS:
        plant = FlexiblePlant(model.with_params(tip_mass=mass))
        for key, ctrl in ctrls.items():
            sine_run = key.startswith("sine")
            task = tasks["sine"] if sine_run else move
            if mass == model.params.tip_mass and key in nominal:
                m = nominal[key]
            else:
                m = run_metrics(simulate(plant, ctrl, task.duration, dist), 1.0,
                                ctrl.reference)
            names = ("max_abs_error_deg",) if sine_run else ("residual_tip_mm",
                                                              "hub_error_deg")
            for name in names:
                out.setdefault(f"{key}_{name}", []).append(m.get(name))
    return out


def rig_section(out, dur, lines, metrics, settings, runs, d):
    """Section 6. ``runs`` and ``d``: section 4's runs and design (the re-tuned composite's
    sine is reused, not run again); section 3's paper-design metrics are reused too."""
    model = ArmModel(n_modes=PAPER["n_modes"])
    sensors = SensorSet.rig()
    rules = RigRules()
    dist = Disturbance(PAPER["disturbance_amplitude"], PAPER["disturbance_frequency"],
                       entry="acceleration")
    sine = Sine(PAPER["reference_amplitude"], PAPER["reference_frequency"])
    tasks = {"sine": RigTask.sine(sine.amplitude, sine.frequency, dur),
             "rest_to_rest": RigTask.rest_to_rest(0.0, 1.0, 0.0, 1.0, R2R_DURATION)}
    quintic = Quintic(0.0, 1.0, 0.0, 1.0)
    rows: dict = {"sine": {}, "rest_to_rest": {}}
    curves: dict = {"sine": [], "rest_to_rest": []}
    design_info: dict = {}
    new_ctrls: dict = {}

    # the paper's design: section 3's sine run; the move run the same way (no limit)
    paper = metrics.get("flexible_paper_design", {})
    rows["sine"]["paper_design"] = _row(paper, "sine", "state (ideal)")
    res, _ = paper_design_on(model, R2R_DURATION, quintic)
    rows["rest_to_rest"]["paper_design"] = _row(run_metrics(res, 1.0, quintic),
                                                "rest_to_rest", "state (ideal)")
    # the re-tuned composite: section 4's sine run (it starts on the reference)
    sine_run = next((r for lab, r, _ in runs.get("sine", ()) if lab == "re-tuned composite"),
                    None)
    if sine_run is not None and d is not None and d.stable:
        m = run_metrics(sine_run, 1.0, sine, with_tip_vibration=sine_run.success)
        rows["sine"]["retuned_composite"] = _row(m, "sine", "state (ideal)")
        curves["sine"].append(("re-tuned composite (state)", sine_run))
        res = simulate(FlexiblePlant(model), d.composite(model, quintic), R2R_DURATION, dist)
        rows["rest_to_rest"]["retuned_composite"] = _row(run_metrics(res, 1.0, quintic),
                                                         "rest_to_rest", "state (ideal)")
        curves["rest_to_rest"].append(("re-tuned composite (state)", res))
    else:
        for kind in rows:
            rows[kind]["retuned_composite"] = {"status": "no_stable_R", "reads": "state (ideal)"}
    # the two designs on the rig's sensors
    lqg_sine = None
    for kind, task in tasks.items():
        rr = _rig_runs(model, sensors, task, rules, dist, kind)
        new_ctrls[kind] = rr["new_design"][3]
        if kind == "sine":
            lqg_sine = rr["rig_lqg"][3]
        lqg_new = NEW_FEEDBACK[kind] == "lqg"
        labels = {"rig_composite": "composite, estimator + feedforward",
                  "rig_lqg": "new design (LQG)" if lqg_new else "feedforward + LQG",
                  "new_design": f"new design ({NEW_FEEDBACK[kind]})"}
        for key, (res, row, info, _) in rr.items():
            rows[kind][key] = row
            design_info.setdefault(kind, {})[key] = _toml_safe(info)
            if key == "new_design" and NEW_FEEDBACK[kind] == "lqg":
                continue      # the LQG's own run: drawn once, under that name
            label = labels[key]
            curves[kind].append((label, res))
            # candidates for the section's animations (the best run of each task is drawn)
            score = row.get("max_abs_error_deg" if kind == "sine" else "residual_tip_mm")
            # section 5's moves run without E(t): say which runs had it
            cond = ", with E(t)" if kind == "rest_to_rest" else ""
            runs.setdefault(kind, []).append((f"{label}, rig sensors{cond}", res, score))

    nominal = {"sine": rows["sine"]["new_design"], "sine_lqg": rows["sine"]["rig_lqg"],
               "move_closed_loop": rows["rest_to_rest"]["new_design"]}
    payloads = _payload_runs(model, sensors, tasks, rules, new_ctrls, lqg_sine, dist,
                             nominal)

    new = {k: rows[k]["new_design"] for k in rows}
    metrics["rig"] = {
        "sine": {**{k: new["sine"].get(k) for k in ("status", "max_abs_error_deg",
                                                     "tip_vibration_mm", "max_abs_torque_Nm",
                                                     "torque_tv_per_s")},
                 **rows["sine"]},
        "rest_to_rest": {**{k: new["rest_to_rest"].get(k)
                            for k in ("status", "residual_tip_mm", "hub_error_deg",
                                      "max_abs_torque_Nm", "torque_tv_per_s")},
                         **rows["rest_to_rest"]},
        "controller_model": {"nonlinearity": model.nonlinearity, "n_modes": model.n_modes,
                             "tip_mass_kg": model.params.tip_mass},
        "payloads": payloads,
        "design_seconds": {kind: {key: design_info[kind][key].get("design_seconds")
                                  for key in design_info[kind]} for kind in design_info}}
    settings["rig"] = {
        "plant": {"kind": "flexible", "nonlinearity": model.nonlinearity,
                  "n_modes": model.n_modes},
        "controller_model": {"nonlinearity": model.nonlinearity, "n_modes": model.n_modes,
                             "tip_mass": model.params.tip_mass},
        "sensors": _sensor_settings(sensors),
        "disturbance": {"amplitude": dist.amplitude, "frequency": dist.frequency,
                        "entry": dist.entry},
        "tasks": {k: {f: getattr(t, f) for f in _TASK_FIELDS[k]} for k, t in tasks.items()},
        "rules": _toml_safe(dataclasses.asdict(rules)),
        "settle_time": 1.0,
        "residual_window_from_s": tasks["rest_to_rest"].move_end + rules.settle_time,
        "design": design_info}

    _figures(out, curves, payloads)
    _report(lines, rows, model, tasks, payloads)


def _figures(out, curves, payloads):
    s = curves["sine"]
    plot_compare([(lab, r.t, np.degrees(r.error)) for lab, r in s], out / "rig_sine_error.png",
                 r"$|\theta_J - \theta^*|$ [deg]",
                 "The paper's sine on the rig: hub error (log scale)", logy=True)
    m = curves["rest_to_rest"]
    plot_compare([(lab, r.t, np.degrees(r.error)) for lab, r in m],
                 out / "rig_rest_to_rest_error.png", r"$|\theta_J - \theta^*|$ [deg]",
                 "Rest-to-rest on the rig: hub error (log scale)", logy=True)
    plot_compare([(lab, r.t, 1e3 * r.u_tip) for lab, r in m],
                 out / "rig_rest_to_rest_tip.png", r"$|u_{tip}|$ [mm]",
                 "Rest-to-rest on the rig: tip deflection (log scale)", logy=True)
    mass = payloads["tip_mass_kg"]
    plot_compare([("closed-loop plan (default)", mass,
                   payloads["move_closed_loop_residual_tip_mm"]),
                  ("open-loop plan", mass, payloads["move_open_loop_residual_tip_mm"]),
                  ("target 0.02 mm", [mass[0], mass[-1]], [0.02, 0.02])],
                 out / "rig_payloads.png", "residual tip [mm]",
                 "Rest-to-rest on the rig off the nominal payload: residual tip after 1.5 s "
                 "(controller on 0.2 kg)", xlabel="plant tip mass [kg]", logy=True, marker="o",
                 decades=3.0)


def _report(lines, rows, model, tasks, payloads):
    lines += [
        "## 6. The paper's task on the rig", "",
        f"Full nonlinear plant (`{model.nonlinearity}`, n = {model.n_modes}), "
        "E(t) = 20 sin t rad/s^2 (acceleration entry), |tau| <= 1.91 N m, Ts = 1 ms. "
        f"Sine: 2 sin(2 pi t) rad, {tasks['sine'].duration:g} s, errors for t >= 1 s; "
        f"rest-to-rest: 1 rad in 1 s, {tasks['rest_to_rest'].duration:g} s, residual tip "
        "and hub error for t >= 1.5 s. Tip vibration: the tip deflection minus the plant's "
        "own periodic forced deflection under exact hub tracking (about 16 cm at the sine's "
        "79 rad/s^2; that part is physics). The rig designs (`flexarm.control.rig`, "
        "`docs/rig.md`) measure with the rig's four sensors at their default resolution and "
        "noise (motor encoder 2^17 and joint encoder 2^20 counts/rev, root strain gauge "
        "1 microstrain rms, tip accelerometer 0.01 m/s^2 rms; seed 0). Their feedforward "
        f"and Kalman filter are designed on the controller's model, the nominal "
        f"`{model.nonlinearity}` n = {model.n_modes} arm with a "
        f"{model.params.tip_mass:g} kg payload (here the plant's own model); the new "
        "design's rest-to-rest path is chosen on simulations of its own closed loop, so "
        "that the controlled arm ends the move at rest on five payloads of 0.15-0.25 kg "
        "(`flexarm.sim.closed_loop_plan`); the composite's is planned open loop, for "
        "exact hub tracking on those payloads.", "",
        "| controller | reads | sine: max abs e [deg] | tip vibration [mm] | peak tau [N m] "
        "| torque TV [N m/s] | move: residual tip [mm] | hub error [deg] | peak tau [N m] "
        "| torque TV [N m/s] |", "|---|---|---|---|---|---|---|---|---|---|"]
    for key, label, _ in RIG_ROWS:
        s, r = rows["sine"][key], rows["rest_to_rest"][key]
        ideal = " *" if "ideal" in s.get("reads", "") else ""

        def cell(row, k):
            if row.get("status") != "ok":
                return row.get("status", "not run") if k in ("max_abs_error_deg",
                                                             "residual_tip_mm") else "-"
            return _fmt(row.get(k))
        lines.append(f"| {label}{ideal} | {s.get('reads')} | "
                     f"{cell(s, 'max_abs_error_deg')} | {cell(s, 'tip_vibration_mm')} | "
                     f"{cell(s, 'max_abs_torque_Nm')} | {cell(s, 'torque_tv_per_s')} | "
                     f"{cell(r, 'residual_tip_mm')} | {cell(r, 'hub_error_deg')} | "
                     f"{cell(r, 'max_abs_torque_Nm')} | {cell(r, 'torque_tv_per_s')} |")
    lines += [
        "",
        "\\* An idealisation: these controllers read the simulated state, modal "
        "coordinates included, which no rig measures. The paper design's rows are section "
        "3's controller (no torque limit, as there); on the sine the run is section 3's own. "
        "The re-tuned composite's sine is section 4's run, which starts on the reference "
        "(the others start from rest); its move starts from rest.", "",
        "Targets of the new design (issue 12, nominal payload): sine max abs e <= 0.002 deg, "
        "tip vibration <= 0.05 mm, peak torque <= 0.5 N m, torque TV <= 30 N m/s; move "
        "residual tip <= 0.02 mm, hub error <= 0.002 deg, torque TV <= 30 N m/s. Off the "
        "nominal payload, and on a plant with more modes, see `docs/rig.md` (robustness, "
        "including what does not hold).", "",
        "![sine error](rig_sine_error.png)",
        "![move error](rig_rest_to_rest_error.png)", "![move tip](rig_rest_to_rest_tip.png)",
        "", "### Off the nominal payload", "",
        "The new design keeps its 0.2 kg model; only the plant's payload changes (issue "
        "12's targets there: sine max abs e <= 0.005 deg; move residual tip <= 0.02 mm and "
        "hub error <= 0.002 deg). On the sine the LQG misses them: off nominal the beam's "
        "steady reaction on the hub differs from the model's at the sine's odd harmonics, "
        "most at 3 Hz, next to a zero of the torque-to-hub channel, and the LQG, which "
        "feeds back the beam's estimated states, pulls the off-nominal beam toward its "
        "model's orbit. The new design's servo reads the two encoders only, and its "
        "internal model holds every harmonic at which the payload range's ends would leave "
        "a joint-encoder count of hub error (1, 3, 5, 7 and 9 Hz). It does not damp the "
        "beam: its clamped modes ring at about their structural damping (`docs/rig.md`, "
        "'The servo feedback').",
        "", "| plant tip mass [kg] | sine, new design (servo): max abs e [deg] | sine, "
        "LQG: max abs e [deg] | move, closed-loop plan: residual tip [mm] | hub error [deg] "
        "| move, open-loop plan: residual tip [mm] | hub error [deg] |",
        "|---|---|---|---|---|---|---|"]
    for i, mass in enumerate(payloads["tip_mass_kg"]):
        lines.append(f"| {mass:g} | {_fmt(payloads['sine_max_abs_error_deg'][i])} | "
                     f"{_fmt(payloads['sine_lqg_max_abs_error_deg'][i])} | "
                     f"{_fmt(payloads['move_closed_loop_residual_tip_mm'][i])} | "
                     f"{_fmt(payloads['move_closed_loop_hub_error_deg'][i])} | "
                     f"{_fmt(payloads['move_open_loop_residual_tip_mm'][i])} | "
                     f"{_fmt(payloads['move_open_loop_hub_error_deg'][i])} |")
    lines += ["", "![move off nominal](rig_payloads.png)", ""]
