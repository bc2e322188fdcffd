"""Section 7: the paper's task on a real harmonic drive (issue 22, ``docs/rig.md``, "On a
drive with friction").

The rig controllers of section 6 run on a plant whose drive is a size-17 harmonic drive
(:class:`flexarm.arm.drive.Drive`), one effect at a time and then all of them.  The
controllers are designed on the nominal model with its linear spring; on a drive with the
catalogue's stiffness curve their feedforward follows that curve
(``RigRules.stiffness_curve``).  Each runs twice:
without friction compensation, and told ``friction_max`` = 0.03 N m
(:mod:`flexarm.control.friction`).  The new design is the servo on the sine and the LQG
on the move, as in section 6.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..arm import ArmModel, SensorSet
from ..arm.drive import Drive
from ..control.rig import RigRules, RigTask
from ..io.plotting import plot_compare
from ..sim import Disturbance, FlexiblePlant, run_metrics, simulate
from ..sim.closed_loop_plan import rig_controller
from .common import PAPER
from .common import fmt as _fmt
from .rig import R2R_DURATION

__all__ = ["drive_section", "DRIVES", "FRICTION_MAX"]

#: the bound the compensated designs are told (N m, motor side): issue 22's
FRICTION_MAX = 0.03

#: the drive rows: key, label, the drive (F_s = 1.5 F_c, v_s = 1 rad/s for friction)
DRIVES = (
    ("linear", "linear spring (today's plant)", Drive()),
    ("friction_0.01", "motor friction F_c = 0.01 N m",
     Drive(coulomb_friction=0.01, static_ratio=1.5)),
    ("friction_0.03", "motor friction F_c = 0.03 N m",
     Drive(coulomb_friction=0.03, static_ratio=1.5)),
    ("hysteresis", "hysteresis loss 1 arcmin", Drive(hysteresis_loss=1.0)),
    ("three_segment", "three-segment stiffness",
     Drive.size_17(lost_motion=0.0, transmission_error=0.0, coulomb_friction=0.0,
                   hysteresis_loss=0.0)),
    ("lost_motion", "lost motion 1 arcmin", Drive.size_17(
        transmission_error=0.0, coulomb_friction=0.0, hysteresis_loss=0.0)),
    ("size_17", "the size-17 drive, everything (`preset = \"size_17\"`)", Drive.size_17()),
)

#: the controllers: key, label, task, feedback
CONTROLLERS = (("servo", "servo (new design, sine)", "sine", "servo"),
               ("lqg_sine", "LQG, sine", "sine", "lqg"),
               ("composite", "composite on the estimate, sine", "sine", "composite"),
               ("lqg_move", "LQG (new design, move)", "rest_to_rest", "lqg"))


def _run(model, ctrl, task, compensated, drive, dist):
    res = simulate(FlexiblePlant(model, drive), ctrl, task.duration, dist)
    m = run_metrics(res, 1.0, ctrl.reference, with_tip_vibration=task.kind == "sine")
    return res, m, ctrl.friction_estimate if compensated else None


#: the drives of a quick run (``flexarm reproduce --quick``, the tests' run)
QUICK_DRIVES = ("linear", "friction_0.03", "size_17")


def drive_section(out, dur, lines, metrics, settings, quick: bool = False):
    """Section 7 (module docstring): the table, its metrics and a figure; ``quick``: the
    drives of :data:`QUICK_DRIVES` only."""
    model = ArmModel(n_modes=PAPER["n_modes"])
    sensors = SensorSet.rig()
    dist = Disturbance(PAPER["disturbance_amplitude"], PAPER["disturbance_frequency"],
                       entry="acceleration")
    tasks = {"sine": RigTask.sine(PAPER["reference_amplitude"],
                                  PAPER["reference_frequency"], dur),
             "rest_to_rest": RigTask.rest_to_rest(0.0, 1.0, 0.0, 1.0, R2R_DURATION)}
    table: dict = {}
    curves = []
    drives = [d for d in DRIVES if not quick or d[0] in QUICK_DRIVES]
    # each controller designed once per nominal curve (simulate resets it before every
    # run): a drive with the catalogue's curve tells the feedforward that curve
    ctrls = {}
    for ckey, _, kind, feedback in CONTROLLERS:
        for comp in (False, True):
            for curve in {d.nominal_curve for _, _, d in drives}:
                rules = RigRules(friction_max=FRICTION_MAX if comp else 0.0,
                                 stiffness_curve=curve)
                ctrls[ckey, comp, curve] = rig_controller(model, sensors, tasks[kind],
                                                          rules, feedback)[0]
    for dkey, _, drive in drives:
        for ckey, _, kind, _ in CONTROLLERS:
            for comp in (False, True):
                res, m, est = _run(model, ctrls[ckey, comp, drive.nominal_curve], tasks[kind],
                                   comp, drive, dist)
                names = (("max_abs_error_deg", "tip_vibration_mm") if kind == "sine"
                         else ("hub_error_deg", "residual_tip_mm"))
                row = {n: m.get(n) for n in names}
                row["status"] = m.get("status")
                row["torque_tv_per_s"] = m.get("torque_tv_per_s")
                row["friction_estimate_Nm"] = est
                table.setdefault(dkey, {}).setdefault(ckey, {})[
                    "compensated" if comp else "plain"] = row
                if dkey == "friction_0.03" and ckey == "servo":
                    curves.append((("told friction_max" if comp else "not compensated"),
                                   res))
    full = table["size_17"]
    metrics["drive"] = {
        "sine": {k: full["servo"]["compensated"][k] for k in
                 ("max_abs_error_deg", "tip_vibration_mm", "friction_estimate_Nm")},
        "rest_to_rest": {k: full["lqg_move"]["compensated"][k] for k in
                         ("residual_tip_mm", "hub_error_deg", "friction_estimate_Nm")},
        "friction_max_Nm": FRICTION_MAX, "table": table}
    settings["drive"] = {"friction_max": FRICTION_MAX,
                         "drives": {k: {f: v for f, v in dataclasses.asdict(d).items()
                                        if v is not None} for k, _, d in drives}}
    plot_compare([(lab, r.t, np.degrees(r.error)) for lab, r in curves],
                 out / "drive_sine_error.png", r"$|\theta_J - \theta^*|$ [deg]",
                 "The servo's sine on motor friction F_c = 0.03 N m: hub error (log scale)",
                 logy=True)
    _report(lines, table, drives)


def _cell(row, key):
    if row.get("status") != "ok":
        return row.get("status") or "-"
    return _fmt(row.get(key), ".2g")


def _report(lines, table, drives):
    lines += [
        "## 7. The paper's task on a real harmonic drive", "",
        "Section 6's rig controllers on plants whose drive is a size-17 harmonic drive "
        "(`flexarm.arm.drive`, docs/model.md: LuGre friction at the motor with F_s = "
        "1.5 F_c and v_s = 1 rad/s, the flexspline's hysteresis, the catalogue's "
        "three-segment stiffness, lost motion, the transmission error), one effect at a "
        "time and then all of them. The controllers are designed on the nominal model, "
        "with its linear spring; on a drive with the catalogue's stiffness curve their "
        "feedforward follows that curve (`controller.rig.stiffness_curve`). Each runs "
        "without friction compensation, and then told "
        f"only a bound, `friction_max = {FRICTION_MAX:g}` N m (`flexarm.control.friction`: "
        "a feedforward along the plan, its level estimated online; on the move also "
        "`flexarm.control.friction_stop`, the stop planned as pulses of the stuck "
        "motor). Sine: max abs hub "
        "error over t >= 1 s [deg]. Move: hub error and residual tip over t >= 1.5 s "
        "[deg / mm]. Each cell gives the plain value, then the compensated one.", "",
        "| drive | " + " | ".join(lab for _, lab, _, _ in CONTROLLERS) + " |",
        "|---|" + "---|" * len(CONTROLLERS)]
    for dkey, dlabel, _ in drives:
        cells = []
        for ckey, _, kind, _ in CONTROLLERS:
            p, c = table[dkey][ckey]["plain"], table[dkey][ckey]["compensated"]
            if kind == "sine":
                cells.append(f"{_cell(p, 'max_abs_error_deg')} / "
                             f"{_cell(c, 'max_abs_error_deg')}")
            else:
                cells.append(f"{_cell(p, 'hub_error_deg')} deg, "
                             f"{_cell(p, 'residual_tip_mm')} mm / "
                             f"{_cell(c, 'hub_error_deg')} deg, "
                             f"{_cell(c, 'residual_tip_mm')} mm")
        lines.append(f"| {dlabel} | " + " | ".join(cells) + " |")
    est = table["friction_0.03"]["servo"]["compensated"]["friction_estimate_Nm"]
    lines += [
        "",
        "Issue 22's targets: on motor friction up to 0.03 N m, the sine within 0.002 deg, "
        "the move within 0.001 deg and 0.01 mm. On the whole drive, the sine within "
        "0.005 deg, the move within 0.002 deg and 0.02 mm. The servo's sine meets the "
        f"friction targets (its estimate at 0.03 N m: {_fmt(est)} N m), and the LQG's "
        "move meets them with its planned stop (without compensation it hunts at rest: "
        "the disturbance estimator integrates the stuck motor's friction). What is not "
        "met yet, and why, is in docs/rig.md, \"On a drive with friction\":",
        "- on the whole drive the move still misses them (the table's last row): the "
        "planned stop's observer takes the gear for the linear spring, and at rest the "
        "gear sits in its soft zone;",
        "- the transmission error's amplitude at the joint, 0.0083 deg, shows in the hub "
        "at the sine's motor speeds, where a 1 kHz loop acting through the motor cannot "
        "cancel it (docs/rig.md, \"The transmission error\");",
        "- lost motion alone, with no friction or hysteresis to damp its crossings, makes "
        "the sine's loops diverge: the gear's stiffness falls towards zero in its soft zone, "
        "below what the loops are stable for (docs/rig.md, \"Lost motion\").", "",
        "![drive sine error](drive_sine_error.png)", ""]
