"""The rig controller across a family of arms and tasks (issue 21): Table I changed one
or several parameters at a time, each arm with a task, the controller designed on that
arm's own nominal model (:func:`flexarm.sim.closed_loop_plan.rig_controller`, the
scenario's default ``feedback = "auto"``) and checked against the targets, or refused in
one line with a physical reason.

The targets, on flexarm's plant (n = 2, the default elastica link, the rig's sensors at
their defaults, E(t) = 20 sin t, |tau| <= 1.91 N m):

* a sine: hub error <= 0.002 deg from one period after the start and tip vibration about
  the plant's own orbit <= 0.05 mm, on the nominal plant;
* a move or a sequence of moves: residual tip <= 0.02 mm and hub error <= 0.002 deg from
  the settle time (0.5 s) after each move, at the payload range's ends (0.75 and 1.25
  times the model's tip mass; the controller keeps its nominal model);
* a given path: hub error <= 0.002 deg and tip within 0.05 mm of the planned deflection,
  from 1 s, on the nominal plant;
* every run: torque TV <= 30 N m/s.

:func:`family_cases` draws the cases (seeded), :func:`run_case` designs and runs one;
``examples/family_study.py`` prints the table of ``docs/rig.md`` and
``tests/test_family.py`` checks every case.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import make_interp_spline

from ..arm import TABLE_I, ArmModel, SensorSet
from ..control.rig import RigRules, RigTask
from ..errors import FlexarmError
from ..sim import Disturbance, FlexiblePlant, simulate
from ..sim.closed_loop_plan import rig_controller
from ..sim.metrics import run_metrics

__all__ = ["Case", "family_cases", "run_case", "NAMED_ARM", "TARGETS", "min_jerk_path",
           "describe_task", "describe_arm"]

#: the arm of issue 21's table: L = 1 m, EI = 151 N m^2, rho A = 1.08 kg/m (an aluminium
#: strip 50 x 8 mm), tip 0.5 kg, K = 4000 N m/rad, N = 80
NAMED_ARM = {"length": 1.0, "bending_stiffness": 151.0, "width": 0.05, "thickness": 0.008,
             "density": 2700.0, "tip_mass": 0.5, "gear_stiffness": 4000.0,
             "gear_ratio": 80.0}
#: the targets (module docstring)
TARGETS = {"hub_deg": 0.002, "tip_vibration_mm": 0.05, "residual_mm": 0.02,
           "tip_deviation_mm": 0.05, "tv_per_s": 30.0}
E = Disturbance(20.0, 1.0, entry="acceleration")
#: after a move's end, the settle time then the residual window (s)
AFTER_MOVE = 2.5


@dataclass
class Case:
    """One arm (changes from Table I) and one task."""

    name: str
    arm: dict
    task: RigTask
    result: dict = field(default_factory=dict)

    @property
    def params(self):
        return TABLE_I.replace(**self.arm)


def min_jerk_path(points, times, dt=0.01):
    """(t, theta) samples, every ``dt`` s, of the minimum-jerk path through ``points``
    (rad) at ``times`` (s), from rest to rest: the quintic spline with zero rate and
    acceleration at both ends (it minimises the integral of theta'''^2 among the
    interpolants with those end conditions)."""
    rest = [(1, 0.0), (2, 0.0)]
    spl = make_interp_spline(times, points, k=5, bc_type=(rest, rest))
    t = np.arange(times[0], times[-1] + 0.5 * dt, dt)
    return t, spl(t)


def _section(length):
    """Table I's beam at another length, its section scaled with it (thickness and width
    times L / 0.7: a geometrically similar beam)."""
    s = length / TABLE_I.length
    h, b = TABLE_I.thickness * s, TABLE_I.width * s
    return {"length": length, "thickness": h, "width": b,
            "bending_stiffness": TABLE_I.bending_stiffness * s**4}


def _draw_arm(rng):
    """One, two or three of the family's parameters changed from Table I: the length (0.5
    to 1 m, the section kept or scaled with it), the tip mass (0-0.5 kg), the gear
    stiffness (2000-20000 N m/rad, log-uniform) and ratio (50-160), the motor inertia
    (x0.5-x2, log-uniform) or the modal damping (0.001-0.02, log-uniform)."""
    options = ["length", "tip_mass", "gear_stiffness", "gear_ratio", "motor_inertia",
               "modal_damping"]
    arm = {}
    for key in rng.choice(options, size=int(rng.integers(1, 4)), replace=False):
        if key == "length":
            L = float(rng.uniform(0.5, 1.0))
            arm.update(_section(L) if rng.random() < 0.5 else {"length": L})
        elif key == "tip_mass":
            arm["tip_mass"] = float(rng.uniform(0.0, 0.5))
        elif key == "gear_stiffness":
            arm["gear_stiffness"] = float(np.exp(rng.uniform(np.log(2e3), np.log(2e4))))
        elif key == "gear_ratio":
            arm["gear_ratio"] = float(rng.uniform(50.0, 160.0))
        elif key == "motor_inertia":
            arm["motor_inertia"] = TABLE_I.motor_inertia * float(2.0 ** rng.uniform(-1, 1))
        else:
            arm["modal_damping"] = float(np.exp(rng.uniform(np.log(1e-3), np.log(2e-2))))
    return arm


def _draw_task(rng, kind):
    if kind == "sine":
        f = float(np.exp(rng.uniform(np.log(0.1), np.log(1.5))))
        A = float(rng.uniform(0.1, 2.0))
        return RigTask.sine(A, f, duration=max(5.0, 3.0 / f))
    if kind == "move":
        d = float(rng.uniform(0.05, 2.0)) * (1 if rng.random() < 0.7 else -1)
        T = float(rng.uniform(0.8, 2.0))
        return RigTask.rest_to_rest(0.0, d, 0.0, T, T + AFTER_MOVE)
    if kind == "sequence":
        w = [0.0] + [float(v) for v in rng.uniform(-1.0, 1.5, 3)]
        T = float(rng.uniform(1.0, 1.5))
        return RigTask.sequence(w, T, 0.5)
    t, th = min_jerk_path([0.0] + [float(v) for v in rng.uniform(-0.8, 1.2, 4)],
                          np.arange(5) * float(rng.uniform(0.8, 1.2)))
    return RigTask.path(t, th, t[-1] + AFTER_MOVE, label="a minimum-jerk path through "
                        "five points")


def family_cases(seed: int = 21, n_random: int = 12) -> list[Case]:
    """The issue's table rows, the named arm's two tasks, and ``n_random`` seeded draws
    (``numpy.random.default_rng(seed)``): an arm of the family with a sine, a move, a
    three-move sequence or a minimum-jerk path through five points, in turn."""
    cases = [
        Case("slow sine", {}, RigTask.sine(1.0, 0.5, 6.0)),
        Case("tip mass 0.4 kg, paper's sine", {"tip_mass": 0.4}, RigTask.sine()),
        Case("tip mass 0.4 kg, 1 rad in 1 s", {"tip_mass": 0.4},
             RigTask.rest_to_rest(0, 1, 0, 1.0, 3.5)),
        Case("length 0.9 m, 1 rad in 1 s", {"length": 0.9},
             RigTask.rest_to_rest(0, 1, 0, 1.0, 3.5)),
        Case("0.2 rad in 0.5 s", {}, RigTask.rest_to_rest(0, 0.2, 0, 0.5, 3.0)),
        Case("gear 4000 N m/rad, 1 rad in 1 s", {"gear_stiffness": 4000.0},
             RigTask.rest_to_rest(0, 1, 0, 1.0, 3.5)),
        Case("modal damping 0.02, 1 rad in 1 s", {"modal_damping": 0.02},
             RigTask.rest_to_rest(0, 1, 0, 1.0, 3.5)),
        Case("named arm, sine 0.5 rad at 0.5 Hz", NAMED_ARM, RigTask.sine(0.5, 0.5, 6.0)),
        Case("named arm, 1 rad in 1 s", NAMED_ARM, RigTask.rest_to_rest(0, 1, 0, 1.0, 3.5)),
    ]
    rng = np.random.default_rng(seed)
    kinds = ("sine", "move", "sequence", "path")
    for i in range(n_random):
        kind = kinds[i % len(kinds)]
        cases.append(Case(f"draw {i + 1}: {kind}", _draw_arm(rng), _draw_task(rng, kind)))
    return cases


def describe_task(task: RigTask) -> str:
    """A task in a few words, for a table."""
    if task.kind == "sine":
        return f"sine {task.amplitude:.3g} rad at {task.frequency:.3g} Hz"
    if task.kind == "rest_to_rest":
        return f"{task.end - task.start:.3g} rad in {task.move_duration:.3g} s"
    if task.kind == "sequence":
        return (", ".join(f"{w:.2g}" for w in task.waypoints) + " rad, "
                f"{task.move_durations[0]:.3g} s moves, {task.holds[0]:.3g} s holds")
    return f"path through 5 points in {task.move_duration:.3g} s"


def describe_arm(arm: dict) -> str:
    """An arm's changes from Table I in a few words."""
    if arm == NAMED_ARM:
        return "the named arm"
    short = {"length": "L", "tip_mass": "m_p", "gear_stiffness": "K", "gear_ratio": "N",
             "motor_inertia": "J_M", "modal_damping": "zeta", "bending_stiffness": "EI"}
    parts = [f"{short[k]} {v:.3g}" for k, v in arm.items() if k in short]
    if "thickness" in arm:
        parts.append("section scaled")
    return ", ".join(parts) or "Table I"


def _run(ctrl, params, task, mass=None, settle=1.0):
    p = params if mass is None else params.replace(tip_mass=mass)
    res = simulate(FlexiblePlant(ArmModel(p, 2)), ctrl, task.duration, E)
    return res, run_metrics(res, settle, ctrl.reference, with_tip_vibration=task.kind == "sine")


def run_case(case: Case, sensors=None) -> dict:
    """Design and run one case; the result (also stored in ``case.result``):
    ``status`` "met", "missed" or "refused", ``reason`` (the refusal's one line),
    ``design_s``, ``feedback`` and, per plant, the metrics the targets read."""
    sensors = SensorSet.rig() if sensors is None else sensors
    params = case.params
    model = ArmModel(params, 2)
    tic = time.perf_counter()
    try:
        ctrl, info = rig_controller(model, sensors, case.task, RigRules(), "auto")
    except FlexarmError as exc:
        case.result = {"status": "refused", "reason": str(exc),
                       "design_s": time.perf_counter() - tic}
        return case.result
    out = {"design_s": time.perf_counter() - tic, "feedback": info["feedback"],
           "plants": {}}
    task = case.task
    ok = True
    if task.kind in ("sine", "path"):
        settle = 1.0 / task.frequency if task.kind == "sine" else 1.0
        res, m = _run(ctrl, params, task, settle=settle)
        row = {"hub_deg": m.get("max_abs_error_deg"), "tv": m.get("torque_tv_per_s"),
               "peak_Nm": m.get("max_abs_torque_Nm"), "status": m["status"]}
        if task.kind == "sine":
            row["tip_vibration_mm"] = m.get("tip_vibration_mm")
            ok &= _le(row["tip_vibration_mm"], TARGETS["tip_vibration_mm"])
        else:
            row["tip_deviation_mm"] = m.get("tip_deviation_mm")
            ok &= _le(row["tip_deviation_mm"], TARGETS["tip_deviation_mm"])
        ok &= _le(row["hub_deg"], TARGETS["hub_deg"]) and _le(row["tv"], TARGETS["tv_per_s"])
        out["plants"][f"{params.tip_mass:.3g} kg"] = row
    else:
        lo, hi = info["payload_range_kg"]
        for mass in (lo, hi):
            res, m = _run(ctrl, params, task, mass)
            row = {"residual_mm": m.get("residual_tip_mm"), "hub_deg": m.get("hub_error_deg"),
                   "tv": m.get("torque_tv_per_s"), "peak_Nm": m.get("max_abs_torque_Nm"),
                   "status": m["status"]}
            ok &= (_le(row["residual_mm"], TARGETS["residual_mm"])
                   and _le(row["hub_deg"], TARGETS["hub_deg"])
                   and _le(row["tv"], TARGETS["tv_per_s"]))
            out["plants"][f"{mass:.3g} kg"] = row
    out["status"] = "met" if ok else "missed"
    case.result = out
    return out


def _le(value, bound) -> bool:
    return value is not None and math.isfinite(value) and value <= bound
