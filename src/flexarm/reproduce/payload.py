"""Section 8: the payload the arm is handed (issue 23, ``docs/rig.md``, "Identifying the
payload online"; ``docs/model.md``, "A payload caught or released").

``rig_sine``'s design for 0.2 kg, told to identify its payload and adapt to it
(``RigRules(identify_payload=True, adapt_payload=True)``), on plants of other payloads and
through a capture, against the same design identifying only.  The controller is not told
the plant's payload.
"""

from __future__ import annotations

from ..arm import ArmModel, SensorSet
from ..arm.capture import PayloadChange
from ..control.rig import RigRules, RigTask
from ..io.plotting import plot_compare
from ..sim import Disturbance, FlexiblePlant, run_metrics, simulate
from ..sim.closed_loop_plan import rig_controller
from .common import PAPER
from .common import fmt as _fmt

__all__ = ["payload_section", "PAYLOADS", "CAPTURE"]

#: the plants' payloads (kg): issue 23's, and the nominal
PAYLOADS = (0.15, 0.175, 0.2, 0.225, 0.25)
#: the capture of issue 23: (time s, payload after kg, run length s, window s); a quick
#: run's is shorter
CAPTURE = (2.5, 0.25, 7.0, 2.0)
CAPTURE_QUICK = (1.0, 0.25, 2.0, 0.5)
#: the runs' length and the window their errors are taken over (s): issue 23's
DURATION, WINDOW = 6.0, 4.0


def _runs(ctrl, model, payloads, duration, window, dist):
    rows, curves = [], []
    for m in payloads:
        plant = FlexiblePlant(model.with_params(tip_mass=m))
        res = simulate(plant, ctrl, duration, dist)
        met = run_metrics(res, window, ctrl.reference, with_tip_vibration=True)
        pay = res.info["payload"]
        k2 = min(int(round(2.0 / ctrl.sample_time)), pay["estimate_kg"].size - 1)
        ad = pay.get("adaptation")
        rows.append({"tip_mass_kg": m, "max_abs_error_deg": met.get("max_abs_error_deg"),
                     "tip_vibration_mm": met.get("tip_vibration_mm"),
                     "torque_tv_per_s": met.get("torque_tv_per_s"),
                     "estimate_at_2s_kg": float(pay["estimate_kg"][k2]),
                     "estimate_kg": pay["final_kg"], "std_kg": pay["final_std_kg"],
                     "out_of_range": pay["out_of_range"],
                     "adaptation": None if ad is None else ad["state"],
                     "adapted_to_kg": None if ad is None else ad.get("estimate_kg")})
        curves.append((f"{m:g} kg", res.t, pay["estimate_kg"]))
    return rows, curves


def _worst(rows):
    off = [r for r in rows if r["tip_mass_kg"] != 0.2]
    return {"max_abs_error_deg": max(r["max_abs_error_deg"] for r in off),
            "tip_vibration_mm": max(r["tip_vibration_mm"] for r in off),
            "max_estimate_error_at_2s_pct": max(
                100.0 * abs(r["estimate_at_2s_kg"] - r["tip_mass_kg"]) / r["tip_mass_kg"]
                for r in rows)}


def payload_section(out, lines, metrics, settings, quick: bool = False):
    """Section 8 (module docstring): the table, its metrics and a figure; ``quick``: the
    range's ends and the nominal payload over 3 s (errors from 2 s), and a capture at 1 s."""
    # quick: from 2 s, after the adapted plan has landed (1.5 s)
    duration, window = (3.0, 2.0) if quick else (DURATION, WINDOW)
    payloads = (0.15, 0.2, 0.25) if quick else PAYLOADS
    model = ArmModel(n_modes=PAPER["n_modes"])
    sensors = SensorSet.rig()
    dist = Disturbance(PAPER["disturbance_amplitude"], PAPER["disturbance_frequency"],
                       entry="acceleration")
    cap = CAPTURE_QUICK if quick else CAPTURE
    length = max(duration, cap[2])
    task = RigTask.sine(PAPER["reference_amplitude"], PAPER["reference_frequency"], length)
    plain = rig_controller(model, sensors, task, RigRules(identify_payload=True), "auto")[0]
    # a quick run designs its plans on the identification family's own grid (13 plans
    # instead of 49: a third of the design time, and between members near the resonance
    # up to 0.87 mm of tip vibration; docs/rig.md)
    refinement = 1 if quick else RigRules().adapt_refinement
    ctrl = rig_controller(model, sensors, task,
                          RigRules(identify_payload=True, adapt_payload=True,
                                   adapt_refinement=refinement), "auto")[0]
    base, _ = _runs(plain, model, payloads, duration, window, dist)
    rows, curves = _runs(ctrl, model, payloads, duration, window, dist)
    t_c, m_c, dur_c, win_c = cap
    res = simulate(FlexiblePlant(model), ctrl, dur_c, dist, events=[PayloadChange(t_c, m_c)])
    met = run_metrics(res, dur_c - win_c, ctrl.reference, with_tip_vibration=True)
    ev = res.info["events"][0]
    capture = {"time_s": t_c, "tip_mass_kg": [0.2, m_c], "window_s": [dur_c - win_c, dur_c],
               "max_abs_error_deg": met.get("max_abs_error_deg"),
               "tip_vibration_mm": met.get("tip_vibration_mm"),
               "kinetic_energy_J": ev["kinetic_energy_J"],
               "estimate_kg": res.info["payload"]["final_kg"]}
    curves.append((f"capture 0.2 -> {m_c:g} kg at {t_c:g} s", res.t,
                   res.info["payload"]["estimate_kg"]))
    metrics["payload"] = {"sine": _worst(rows), "sine_without_adaptation": _worst(base),
                          "table": rows, "table_without_adaptation": base,
                          "window_s": [window, duration], "adaptation": True,
                          "capture": capture}
    settings["payload"] = {"payloads_kg": list(payloads), "duration_s": duration,
                           "window_start_s": window, "identify_payload": True,
                           "adapt_payload": True, "adapt_refinement": refinement,
                           "capture": {"time_s": t_c, "tip_mass_kg": m_c,
                                       "duration_s": dur_c, "window_s": win_c}}
    plot_compare(curves, out / "payload_estimate.png", "payload estimate [kg]",
                 "The payload identified online from the strain gauge and the accelerometer")
    _report(lines, rows, base, capture, window, duration)


def _report(lines, rows, base, capture, window, duration):
    """The section's text and table."""
    lines += [
        "## 8. The payload the arm is handed", "",
        "`rig_sine`'s design for 0.2 kg on plants of other payloads. It identifies its "
        "payload online (`controller.rig.identify_payload`: the strain gauge and the "
        "accelerometer against a family of beams under the plan) and moves its "
        "feedforward onto the identified payload's plan (`controller.rig.adapt_payload`: "
        "the torque follows the estimate from the start, the hub path switches at 0.5 s "
        "onto a transition that lands that payload's beam on its own orbit; docs/rig.md, "
        "\"Adapting to the payload\"). The controller is not told the plant's payload. "
        f"Errors over [{window:g}, {duration:g}] s; tip vibration about the plant's own "
        "orbit; \"without\": the same design identifying only.", "",
        "| plant payload [kg] | estimate at 2 s [kg] | adapted to [kg] | "
        "hub error [deg] (without) | tip vibration [mm] (without) | torque TV [N m/s] |",
        "|---|---|---|---|---|---|"]
    for r, b in zip(rows, base, strict=True):
        flag = " (out of range)" if r["out_of_range"] else ""
        to = (f"{r['adapted_to_kg']:.5f}" if r["adaptation"] == "adapted"
              else str(r["adaptation"]))
        lines.append(f"| {r['tip_mass_kg']:g} | {r['estimate_at_2s_kg']:.5f}{flag} | {to} | "
                     f"{_fmt(r['max_abs_error_deg'], '.2g')} "
                     f"({_fmt(b['max_abs_error_deg'], '.2g')}) | "
                     f"{_fmt(r['tip_vibration_mm'], '.4g')} "
                     f"({_fmt(b['tip_vibration_mm'], '.3g')}) | "
                     f"{_fmt(r['torque_tv_per_s'], '.3g')} |")
    lines.append("")
    t0, t1 = capture["window_s"]
    lines += [
        f"A capture: the tip catches 0.05 kg at rest at {capture['time_s']:g} s "
        "(`scenarios/rig_capture.toml`; momentum conserved, kinetic energy "
        f"{capture['kinetic_energy_J'][0]:.1f} -> {capture['kinetic_energy_J'][1]:.1f} J). "
        f"Over [{t0:g}, {t1:g}] s: hub error {_fmt(capture['max_abs_error_deg'], '.2g')} "
        f"deg, tip vibration {_fmt(capture['tip_vibration_mm'], '.3g')} mm. The "
        "identifier stopped at the switch (its family follows the nominal path), so its "
        f"estimate ({capture['estimate_kg']:.4f} kg) is the old payload's, and so is the "
        "plan it switched to: following a capture is not built yet (docs/rig.md, "
        "\"Adapting to the payload\").", ""]
    lines += ["![payload estimate](payload_estimate.png)", ""]
