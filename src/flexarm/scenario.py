"""Scenario files: TOML settings -> plant, controller, disturbance, simulation objects.

Every table and key is checked; an unknown key, a wrong type or a value out of range is a
:class:`ConfigError` naming the dotted key.  :func:`resolve` fills in every default, and
the resolved settings are what ``settings.toml`` records next to each output.
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .arm import MAX_MODES, NONLINEARITIES, ArmModel, ArmParameters, Sensor, SensorSet
from .arm.capture import PayloadChange
from .arm.drive import Drive
from .arm.sensors import RIG_DEFAULTS, SENSOR_KINDS
from .control import (
    PD,
    SMC,
    Composite,
    ComputedTorque,
    FastFeedback,
    FuzzySMC,
    MoveSequence,
    NoReference,
    OpenLoop,
    Quintic,
    Sine,
    TableReference,
)
from .control.design import RIG_TORQUE_LIMIT
from .control.lti import LinearController
from .control.payload_adaptation import MAX_REFINEMENT, REFINEMENT
from .control.references import read_csv_columns, sequence_legs
from .control.rig import (
    FEEDBACKS,
    FILTER_RULES,
    LINK_NOISE_RULES,
    REFERENCE_STATES,
    RigRules,
    RigTask,
)
from .errors import ConfigError
from .io.tomlfile import load_toml
from .sim import (
    DISTURBANCE_ENTRIES,
    ETD4,
    INTEGRATORS,
    RK4,
    Disturbance,
    FlexiblePlant,
    Recorder,
    RigidPlant,
    run_metrics,
    simulate,
)
from .sim.closed_loop_plan import PLANS, rig_controller
from .sim.integrator import check_etd4, default_integrator_name, make_integrator

__all__ = ["Scenario", "load_scenario", "resolve", "resolve_model", "build"]

SLOW_TYPES = ("smc", "fsmc", "pd", "computed_torque")
#: "none" is zero motor torque: what a scenario without a [controller] table runs;
#: "rig" the measurement-feedback design of flexarm.control.rig (docs/rig.md)
CONTROLLER_TYPES = ("none", "openloop") + SLOW_TYPES + ("composite", "rig", "statespace")

# --- schema: key -> (kind, default, low, high); kind in num, int, str, bool, list, any ----
_NUM = "num"
_INT = "int"
_STR = "str"
_BOOL = "bool"
_LIST = "list"
_STRLIST = "strlist"

MODEL_KEYS = {"n_modes": (_INT, 2, 1, MAX_MODES),
              "nonlinearity": (_STR, NONLINEARITIES[0], NONLINEARITIES, None)}
SIM_KEYS = {
    "plant": (_STR, "flexible", ("flexible", "rigid"), None),
    "duration": (_NUM, 5.0, 0.0, 1e5),
    "record_rate": (_NUM, 1000.0, 0.0, 1e7),
    # None: the default for the model and plant (flexarm.sim.integrator.default_integrator)
    "integrator": (_STR, None, INTEGRATORS, None),
    "omega_h": (_NUM, 0.5, 0.0, 2.0),
    "theta_J0": (_NUM, 0.0, -1e4, 1e4),
    "dtheta_J0": (_NUM, 0.0, -1e4, 1e4),
    "theta_M0": (_NUM, None, -1e6, 1e6),
    "dtheta_M0": (_NUM, None, -1e6, 1e6),
    "q0": (_LIST, [], None, None),
    "dq0": (_LIST, [], None, None),
    "quantization": (_LIST, [0.0, 0.0], None, None),
    "noise_std": (_NUM, 0.0, 0.0, 1e3),
    "seed": (_INT, 0, 0, 2**63 - 1),
}
REF_KEYS = {
    "type": (_STR, "none", ("none", "sine", "quintic", "sequence", "csv"), None),
    "amplitude": (_NUM, 2.0, -1e4, 1e4),
    "frequency": (_NUM, 1.0, 0.0, 1e4),
    "phase": (_NUM, 0.0, -1e4, 1e4),
    "offset": (_NUM, 0.0, -1e4, 1e4),
    "start": (_NUM, 0.0, -1e4, 1e4),
    "end": (_NUM, 1.0, -1e4, 1e4),
    "t0": (_NUM, 0.0, 0.0, 1e5),
    "move_duration": (_NUM, 1.0, 0.0, 1e5),
    # a sequence of quintic moves: N + 1 angles (rad), N durations and N - 1 holds (s; one
    # number is taken for all)
    "waypoints": (_LIST, [0.0, 1.0], None, None),
    "move_durations": (_LIST, [1.0], None, None),
    "holds": (_LIST, [], None, None),
    "file": (_STR, "", None, None),
}
REF_USED = {"none": (), "sine": ("amplitude", "frequency", "phase", "offset"),
            "quintic": ("start", "end", "t0", "move_duration"),
            "sequence": ("waypoints", "move_durations", "holds", "t0"), "csv": ("file",)}
DIST_KEYS = {
    "amplitude": (_NUM, 0.0, -1e6, 1e6),
    "frequency": (_NUM, 1.0, 0.0, 1e6),
    "phase": (_NUM, 0.0, -1e4, 1e4),
    "offset": (_NUM, 0.0, -1e6, 1e6),
    "entry": (_STR, "acceleration", tuple(DISTURBANCE_ENTRIES), None),
}
COMMON_CTRL = {
    "type": (_STR, "openloop", CONTROLLER_TYPES, None),
    "sample_time": (_NUM, 1e-3, 0.0, 10.0),
    "torque_limit": (_NUM, 0.0, 0.0, 1e6),
}
SLOW_KEYS = {
    "smc": {"lambda": (_NUM, 70.0, 0.0, 1e6), "gain": (_NUM, 22.0, 0.0, 1e8),
            "boundary_layer": (_NUM, 0.0, 0.0, 1e6)},
    "fsmc": {"lambda": (_NUM, 70.0, 0.0, 1e6), "rho": (_NUM, 2.0, 0.0, 1e8),
             "disturbance_bound": (_NUM, 20.0, 0.0, 1e8), "xi": (_NUM, 2.0, 0.0, 1e8),
             "input_gain_s": (_NUM, None, 0.0, 1e12), "input_gain_ds": (_NUM, None, 0.0, 1e12),
             "output_gain": (_NUM, None, 0.0, 1e12),
             "defuzzification": (_STR, "weighted_average", ("weighted_average", "centroid"), None),
             "interpretation": (_STR, "additive", ("additive", "adaptive"), None),
             "tnorm": (_STR, "min", ("min", "product"), None),
             "adaptation_rate": (_NUM, 100.0, 0.0, 1e12), "rho_min": (_NUM, 0.0, 0.0, 1e8),
             "rho_max": (_NUM, 100.0, 0.0, 1e8), "boundary_layer": (_NUM, 0.0, 0.0, 1e6),
             "s_gain": (_NUM, None, 1e-6, 1e12), "ds_filter": (_NUM, 0.0, 0.0, 1e6)},
    "pd": {"kp": (_NUM, 10.0, 0.0, 1e12), "kd": (_NUM, 1.0, 0.0, 1e12),
           "feedforward": (_BOOL, False, None, None)},
    "computed_torque": {"kp": (_NUM, 400.0, 0.0, 1e12), "kd": (_NUM, 40.0, 0.0, 1e12)},
    "openloop": {"torque_file": (_STR, "", None, None)},
    "statespace": {"file": (_STR, "", None, None)},
    "none": {},
}
FAST_KEYS = {"gain": (_STR, "lqr", None, None), "Q": (_LIST, [100.0, 10.0, 10.0, 10.0], None, None),
             "R": (_NUM, 100.0, 0.0, 1e12),
             "form": (_STR, "corrected", ("corrected", "paper"), None)}
#: [controller.rig]: the rules' knobs (flexarm.control.rig.RigRules); 0 for r, t_join: by rule
RIG_KEYS = {
    "disturbance_bound": (_NUM, 20.0, 0.0, 1e6),
    "disturbance_frequency": (_NUM, 1.0, 0.0, 1e4),
    "dist_order": (_INT, 2, 0, 4),
    "link_noise": (_STR, "robust", LINK_NOISE_RULES, None),
    "robust_damping": (_NUM, 0.001, 0.0, 1.0),
    "filters": (_STR, "all", FILTER_RULES, None),
    "post_filter_noise": (_NUM, 1.0, 0.0, 1e6),
    "separation": (_NUM, 2.0, 1.0, 100.0),
    "integral": (_BOOL, True, None, None),
    "internal_model": (_BOOL, True, None, None),
    "anti_windup": (_BOOL, True, None, None),
    "r": (_NUM, 0.0, 0.0, 1e12),
    # absent: the controller model's tip mass +-25 % (flexarm.control.rig.RigRules.for_model)
    "payload_min": (_NUM, None, 0.0, 1e3),
    "payload_max": (_NUM, None, 0.0, 1e3),
    "payload_models": (_INT, 5, 1, 8),
    "t_join": (_NUM, 0.0, 0.0, 1e3),
    "reference_state": (_STR, "plan", REFERENCE_STATES, None),
    "settle_time": (_NUM, 0.5, 0.01, 10.0),
    # the motor-side friction the design is told a bound of (flexarm.control.friction)
    "friction_max": (_NUM, 0.0, 0.0, 1e3),
    # identify the payload online (flexarm.control.payload; a sine task)
    "identify_payload": (_BOOL, False, None, None),
    "adapt_payload": (_BOOL, False, None, None),
    "adapt_refinement": (_INT, REFINEMENT, 1, MAX_REFINEMENT),
    "plan": (_STR, "closed_loop", PLANS, None),
    "gear_min": (_NUM, 0.7, 0.0, 1.0),
    "gear_max": (_NUM, 1.5, 1.0, 1e3),
}
#: the keys every rig run's metrics.json carries (None where the task has none)
RIG_METRICS = ("max_abs_error_deg", "tip_vibration_mm", "residual_tip_mm", "hub_error_deg",
               "tip_deviation_mm", "max_abs_torque_Nm", "torque_tv_per_s")
METRIC_KEYS = {"settle_time": (_NUM, 1.0, 0.0, 1e5),
               "residual_delay": (_NUM, 0.5, 0.0, 1e5),
               "settling_band": (_NUM, 0.02, 0.0, 1.0),
               "tip_vibration": (_BOOL, False, None, None)}
SENSOR_KEYS = {"ideal": (_BOOL, True, None, None),
               "channels": (_STRLIST, list(SENSOR_KINDS), SENSOR_KINDS, None),
               "delay": (_INT, 0, 0, 1),
               "seed": (_INT, 0, 0, 2**63 - 1)}
CHANNEL_KEYS = {
    "motor_encoder": {"counts_per_rev": (_INT, RIG_DEFAULTS["motor_encoder"]["counts_per_rev"],
                                         0, 2**40),
                      "noise_std": (_NUM, 0.0, 0.0, 1.0)},
    "joint_encoder": {"counts_per_rev": (_INT, RIG_DEFAULTS["joint_encoder"]["counts_per_rev"],
                                         0, 2**40),
                      "noise_std": (_NUM, 0.0, 0.0, 1.0)},
    "strain_gauge": {"noise_std": (_NUM, RIG_DEFAULTS["strain_gauge"]["noise_std"], 0.0, 1.0),
                     "position": (_NUM, 0.0, 0.0, 1e3)},
    "accelerometer": {"noise_std": (_NUM, RIG_DEFAULTS["accelerometer"]["noise_std"], 0.0,
                                    1e6)},
}
#: every channel's range and its injected faults (flexarm.arm.sensors.SensorSpec)
_FAULT_KEYS = {"full_scale": (_NUM, math.inf, 1e-12, 1e12),
               "dropout": ("pairs", [], None, None),
               "stuck_at": (_NUM, math.inf, 0.0, 1e5),
               "saturation": (_NUM, math.inf, 1e-12, 1e12),
               "outlier_rate": (_NUM, 0.0, 0.0, 1e4),
               "outlier_size": (_NUM, 0.0, 0.0, 1e12)}
for _kind, _keys in CHANNEL_KEYS.items():
    _keys.update(_FAULT_KEYS)
    if "full_scale" in RIG_DEFAULTS[_kind]:
        _keys["full_scale"] = (_NUM, RIG_DEFAULTS[_kind]["full_scale"], 1e-12, 1e12)
TOP_KEYS = ("arm", "model", "drive", "controller", "reference", "disturbance", "simulation",
            "metrics", "events",
            "sensors", "title", "description")
#: an [[events]] entry: a payload caught or released at the tip (flexarm.arm.capture)
EVENT_KEYS = ("time", "tip_mass", "tip_inertia")


def _check(key, value, spec):
    kind, _default, lo, hi = spec
    if kind == _NUM:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{key} = {value!r} is not a number")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{key} = {value} is not finite")
        if lo is not None and not (lo <= value <= hi):
            raise ConfigError(f"{key} = {value:g} is out of range: allowed {lo:g} to {hi:g}")
        return value
    if kind == _INT:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key} = {value!r} is not a whole number; allowed {lo} to {hi}")
        if not lo <= value <= hi:
            raise ConfigError(f"{key} = {value} is out of range: allowed {lo} to {hi}")
        return value
    if kind == _STR:
        if not isinstance(value, str):
            raise ConfigError(f"{key} = {value!r} is not a string")
        if lo is not None and value not in lo:
            raise ConfigError(f"{key} = {value!r} is not allowed; choose one of " + ", ".join(lo))
        return value
    if kind == _BOOL:
        if not isinstance(value, bool):
            raise ConfigError(f"{key} = {value!r} is not true or false")
        return value
    if kind == _STRLIST:
        vals = value if isinstance(value, list) else [value]
        for i, v in enumerate(vals):
            if not isinstance(v, str) or v not in lo:
                raise ConfigError(f"{key}[{i}] = {v!r} is not allowed; choose from "
                                  + ", ".join(lo))
        return list(vals)
    if kind == "pairs":
        if not isinstance(value, list):
            raise ConfigError(f"{key} = {value!r} is not a list of [start, duration] pairs")
        for i, v in enumerate(value):
            if (not isinstance(v, list) or len(v) != 2
                    or not all(isinstance(a, int | float) and not isinstance(a, bool)
                               and math.isfinite(a) for a in v) or v[0] < 0 or v[1] <= 0):
                raise ConfigError(f"{key}[{i}] = {v!r} is out of range: must be [start >= 0, "
                                  "duration > 0] (s)")
        return [tuple(float(a) for a in v) for v in value]
    if kind == _LIST:
        vals = value if isinstance(value, list) else [value]
        out = []
        for i, v in enumerate(vals):
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ConfigError(f"{key}[{i}] = {v!r} is not a finite number")
            out.append(float(v))
        return out
    return value


def _table(data, name, keys, required=False):
    if name is None:
        tab = data
        name = ""
    else:
        tab = data.get(name.split(".")[-1], {}) if isinstance(data, dict) else {}
    if not isinstance(tab, dict):
        raise ConfigError(f"{name} must be a table")
    out = {}
    for k, v in tab.items():
        if k not in keys:
            raise ConfigError(f"{name}.{k} is not a known setting; known: " + ", ".join(keys))
        out[k] = _check(f"{name}.{k}", v, keys[k])
    for k, spec in keys.items():
        out.setdefault(k, copy.deepcopy(spec[1]))
    return out


def _check_top(raw):
    if not isinstance(raw, dict):
        raise ConfigError("the scenario must be a TOML table")
    for k in raw:
        if k not in TOP_KEYS:
            raise ConfigError(f"{k} is not a known scenario table; known: " + ", ".join(TOP_KEYS))


def resolve_model(raw: dict) -> dict:
    """The ``[arm]`` and ``[model]`` tables of a scenario, checked and filled in.

    For what needs the arm alone (``flexarm modes --config``, ``flexarm animate``): the
    other tables are not read, so a file with only ``[arm]`` is enough, and a full
    scenario is not refused over a controller setting the arm does not need.
    """
    _check_top(raw)
    arm_raw = raw.get("arm", {})
    params = ArmParameters.from_dict(arm_raw if isinstance(arm_raw, dict) else None)
    model = _table(raw, "model", MODEL_KEYS)
    params.damping_ratios(model["n_modes"])  # list length must match n_modes
    return {"arm": params.to_dict(), "model": model}


def _stiffness_curve(value, drive: dict):
    """controller.rig.stiffness_curve resolved: ``"linear"``, or the [K1, K2, K3, T1, T2]
    the feedforward inverts; ``"drive"`` (the default) is the plant's [drive] curve, the
    catalogue's, where it has one: nominal data, like the model's K."""
    if value == "drive":
        curve = Drive(**drive).nominal_curve
        return "linear" if curve is None else list(curve)
    if value == "linear":
        return "linear"
    if isinstance(value, list):
        RigRules(stiffness_curve=tuple(value))          # its checks, one line each
        return [float(v) for v in value]
    raise ConfigError(f"controller.rig.stiffness_curve = {value!r} is not allowed: give "
                      "'drive' (the [drive] table's curve), 'linear' or [K1, K2, K3, T1, T2] "
                      "(N m/rad, N m)")


def _resolve_events(events, out) -> list:
    """[[events]]: payload changes at the tip during the run, in time order, each checked
    as the arm's payload (flexarm.arm.parameters) and inside the run."""
    if not isinstance(events, list) or not all(isinstance(e, dict) for e in events):
        raise ConfigError("events must be an array of tables ([[events]] with time, "
                          "tip_mass and optionally tip_inertia)")
    res = []
    for e in events:
        for k in e:
            if k not in EVENT_KEYS:
                raise ConfigError(f"events.{k} is not an event setting; known: "
                                  + ", ".join(EVENT_KEYS))
        for k in ("time", "tip_mass"):
            if k not in e:
                raise ConfigError(f"events.{k} is missing: each [[events]] entry needs time "
                                  "(s) and tip_mass (kg)")
        ev = PayloadChange(e["time"], e["tip_mass"], e.get("tip_inertia"))
        duration = out["simulation"]["duration"]
        if not 0.0 < ev.time < duration:
            raise ConfigError(f"events.time = {ev.time:g} s is out of range: an event must "
                              f"lie inside the run, 0 < time < simulation.duration = "
                              f"{duration:g} s")
        changes = {"tip_mass": ev.tip_mass}
        if ev.tip_inertia is not None:
            changes["tip_inertia"] = ev.tip_inertia
        ArmParameters(**{**out["arm"], **changes})      # the arm's own payload bounds
        res.append(ev.describe())
    if res and out["model"]["nonlinearity"] != "elastica":
        raise ConfigError(f"events: a payload changed during a run needs model.nonlinearity "
                          f"= 'elastica' (given {out['model']['nonlinearity']!r})")
    if res and out["simulation"]["plant"] == "rigid":
        raise ConfigError("events: a payload changed during a run needs simulation.plant = "
                          "'flexible'")
    return sorted(res, key=lambda d: d["time"])


def resolve(raw: dict, base_dir: Path | None = None) -> dict:
    """Validate a scenario dict and fill in every default (the content of settings.toml)."""
    _check_top(raw)
    base_dir = Path(".") if base_dir is None else Path(base_dir)
    out: dict = {}
    for k in ("title", "description"):
        if k in raw:
            out[k] = _check(k, raw[k], (_STR, "", None, None))
    out.update(resolve_model(raw))
    out["simulation"] = _table(raw, "simulation", SIM_KEYS)
    out["reference"] = _resolve_reference(raw, base_dir)
    out["disturbance"] = _table(raw, "disturbance", DIST_KEYS)
    out["controller"] = _resolve_controller(raw.get("controller"), base_dir, out)
    out["metrics"] = _table(raw, "metrics", METRIC_KEYS)
    out["sensors"] = _resolve_sensors(raw)
    # the plant's drive (flexarm.arm.drive): the linear spring unless [drive] says more
    drive_raw = raw.get("drive", {})
    if not isinstance(drive_raw, dict):
        raise ConfigError("drive must be a table of drive settings (flexarm.arm.drive)")
    # the settings left to their rule (None) are left out: TOML has no null
    out["drive"] = {k: v for k, v in asdict(Drive.from_settings(drive_raw)).items()
                    if v is not None}
    rig = out["controller"].get("rig")
    if rig is not None:
        rig["stiffness_curve"] = _stiffness_curve(rig["stiffness_curve"], out["drive"])
    out["events"] = _resolve_events(raw.get("events", []), out)
    sim = out["simulation"]
    if sim["duration"] <= 0:
        raise ConfigError(f"simulation.duration = {sim['duration']:g} is out of range: "
                          "must be > 0 (s)")
    if sim["record_rate"] <= 0:
        raise ConfigError("simulation.record_rate = 0 is out of range: must be > 0 (Hz)")
    if sim["omega_h"] <= 0:
        raise ConfigError("simulation.omega_h = 0 is out of range: must be > 0 and <= 2")
    nl, rigid = out["model"]["nonlinearity"], sim["plant"] == "rigid"
    if sim["integrator"] is None:
        sim["integrator"] = default_integrator_name(nl, rigid)
    elif sim["integrator"] == "etd4":
        check_etd4(nl, rigid)
    N = out["arm"]["gear_ratio"]
    if sim["theta_M0"] is None:
        sim["theta_M0"] = N * sim["theta_J0"]
    if sim["dtheta_M0"] is None:
        sim["dtheta_M0"] = N * sim["dtheta_J0"]
    n = out["model"]["n_modes"]
    for key in ("q0", "dq0"):
        if sim[key] and len(sim[key]) != n:
            raise ConfigError(f"simulation.{key} has {len(sim[key])} values; model.n_modes = {n}")
    if len(sim["quantization"]) not in (1, 2) or min(sim["quantization"]) < 0:
        raise ConfigError("simulation.quantization must be one or two values >= 0 (rad)")
    return out


def _resolve_sensors(raw):
    """[sensors]: absent, the ideal full state; present, the rig's channels by default."""
    if "sensors" not in raw:
        return {"ideal": True}
    tab = raw["sensors"]
    if not isinstance(tab, dict):
        raise ConfigError("sensors must be a table")
    flat = {k: v for k, v in tab.items() if k not in CHANNEL_KEYS}
    spec = dict(SENSOR_KEYS)
    spec["ideal"] = (_BOOL, False, None, None)
    res = _table({"sensors": flat}, "sensors", spec)
    if res["ideal"]:
        extra = [k for k in tab if k != "ideal"]
        if extra:
            raise ConfigError(f"sensors.{extra[0]} is not used with sensors.ideal = true "
                              "(the ideal measurement is the full state)")
        return {"ideal": True}
    for k in tab:
        if k in CHANNEL_KEYS and k not in res["channels"]:
            raise ConfigError(f"sensors.{k} is set but {k} is not in sensors.channels")
    for k in res["channels"]:
        res[k] = _table({k: tab.get(k, {})}, f"sensors.{k}", CHANNEL_KEYS[k])
    SensorSet.from_settings(res)   # the set's own checks (an empty or repeated channel)
    return res


def _resolve_reference(raw, base_dir):
    ref = _table(raw, "reference", REF_KEYS)
    typ = ref["type"]
    kept = {"type": typ}
    for k in REF_USED[typ]:
        kept[k] = ref[k]
    if typ == "quintic" and kept["move_duration"] <= 0:
        raise ConfigError("reference.move_duration = 0 is out of range: must be > 0 (s)")
    if typ == "csv":
        if not kept["file"]:
            raise ConfigError("reference.file must name a CSV with columns t, theta")
        kept["file"] = str((base_dir / kept["file"]).resolve())
    return kept


def _resolve_controller(craw, base_dir, out):
    if craw is None:
        # no [controller] at all: the arm runs free (zero torque), and the type says so
        craw = {"type": "none"}
    if not isinstance(craw, dict):
        raise ConfigError("controller must be a table")
    if "type" not in craw and "torque_file" not in craw:
        # a torque file alone still means openloop, as it always has
        raise ConfigError("controller.type is not given; choose one of "
                          + ", ".join(CONTROLLER_TYPES) + " (or leave out [controller] "
                          "for zero torque)")
    typ = _check("controller.type", craw.get("type", "openloop"), COMMON_CTRL["type"])
    sub_tables = {"model", "slow", "fast", "rig"}
    if typ == "composite":
        keys = dict(COMMON_CTRL)
        keys["slow_type"] = (_STR, "fsmc", SLOW_TYPES, None)
    elif typ == "rig":
        keys = dict(COMMON_CTRL)
        keys["torque_limit"] = (_NUM, RIG_TORQUE_LIMIT, 0.0, 1e6)   # the rig motor's peak
        keys["feedback"] = (_STR, "auto", FEEDBACKS, None)
    else:
        keys = {**COMMON_CTRL, **SLOW_KEYS[typ]}
    flat = {k: v for k, v in craw.items() if k not in sub_tables}
    res = _table({"controller": flat}, "controller", keys)
    for k in sub_tables:
        if k == "rig" and k in craw and typ != "rig":
            raise ConfigError("controller.rig is only allowed with controller.type = rig")
        if k in ("slow", "fast") and k in craw and typ != "composite":
            raise ConfigError(f"controller.{k} is only allowed with controller.type = composite")
    if typ == "rig":
        rig_raw = craw.get("rig", {})
        curve = "drive"
        if isinstance(rig_raw, dict) and "stiffness_curve" in rig_raw:
            rig_raw = dict(rig_raw)
            curve = rig_raw.pop("stiffness_curve")
        res["rig"] = _table({"rig": rig_raw}, "controller.rig", RIG_KEYS)
        r = res["rig"]
        r["stiffness_curve"] = curve        # resolved against [drive] in resolve()
        lo, hi = r["payload_min"], r["payload_max"]
        if (lo is None) != (hi is None):
            given = "payload_min" if hi is None else "payload_max"
            raise ConfigError(f"controller.rig.{given} is given alone: give payload_min and "
                              "payload_max together, or neither (the controller model's tip "
                              "mass +-25 %)")
        if lo is not None and not (0 <= lo <= hi and hi > 0):
            raise ConfigError(f"controller.rig.payload_min = {lo:g} and "
                              f"payload_max = {hi:g} are out of range: need "
                              "0 <= payload_min <= payload_max, payload_max > 0 (kg)")
        rtype = out["reference"]["type"]
        if rtype not in ("sine", "quintic", "sequence", "csv"):
            raise ConfigError(f"reference.type = {rtype!r} cannot be planned for "
                              "controller.type = 'rig': it needs a sine (started from rest "
                              "onto its periodic orbit), a quintic or a sequence (planned "
                              "rest-to-rest moves between the same angles in the same "
                              "times) or a csv path (from rest to rest)")
    if typ == "statespace":
        if not res["file"]:
            raise ConfigError("controller.file must name a .npz with the arrays A, B, C, D "
                              "of a discrete controller (numpy.savez)")
        res["file"] = str((base_dir / res["file"]).resolve())
    if typ == "openloop":
        if not res["torque_file"]:
            raise ConfigError("controller.torque_file must name a CSV with columns t, tau")
        res["torque_file"] = str((base_dir / res["torque_file"]).resolve())
    if typ == "composite":
        slow_raw = craw.get("slow", {})
        res["slow"] = _table({"slow": slow_raw}, "controller.slow", SLOW_KEYS[res["slow_type"]])
        if "fast" in craw and craw["fast"] is False:
            res["fast"] = {"gain": "none"}
        else:
            fast_raw = dict(craw.get("fast", {}))
            gain = fast_raw.get("gain", "lqr")
            if isinstance(gain, list):
                fast_raw["gain"] = "given"
                res_fast = _table({"fast": fast_raw}, "controller.fast", FAST_KEYS)
                res_fast["gain"] = _check("controller.fast.gain", gain, (_LIST, [], None, None))
            else:
                res_fast = _table({"fast": fast_raw}, "controller.fast", FAST_KEYS)
                if res_fast["gain"] not in ("lqr", "dlqr", "paper", "none"):
                    raise ConfigError(f"controller.fast.gain = {res_fast['gain']!r} is not "
                                      "allowed; choose lqr, dlqr, paper, none or a list of "
                                      "gains")
            res["fast"] = res_fast
    # the model the controller is designed on: the plant's arm and [model] unless set
    m = craw.get("model", {})
    if not isinstance(m, dict):
        raise ConfigError("controller.model must be a table of arm parameters (and "
                          "n_modes, nonlinearity)")
    base = dict(out["arm"])
    structure = {k: m[k] for k in MODEL_KEYS if k in m}
    for k, v in m.items():
        if k not in base and k not in MODEL_KEYS:
            raise ConfigError(f"controller.model.{k} is not a known arm parameter; known: "
                              + ", ".join(list(base) + list(MODEL_KEYS)))
        if k in base:
            base[k] = v
    res["model"] = ArmParameters.from_dict(base, "controller.model").to_dict()
    mk = _table({"model": structure}, "controller.model", MODEL_KEYS)
    for k in MODEL_KEYS:
        res["model"][k] = mk[k] if k in structure else out["model"][k]
    return res


@dataclass
class Scenario:
    """The objects a resolved scenario describes."""

    settings: dict
    model: ArmModel
    controller_model: ArmModel
    plant: object
    controller: object
    disturbance: Disturbance
    integrator: RK4 | ETD4
    recorder: Recorder
    sensor: Sensor
    duration: float
    x0: np.ndarray
    events: tuple = ()

    @property
    def reference(self):
        return getattr(self.controller, "reference", NoReference())

    def run(self, progress: bool | None = False):
        """Simulate the scenario: the :class:`flexarm.sim.SimulationResult`;
        ``progress`` as in :func:`flexarm.simulate`."""
        return simulate(self.plant, self.controller, self.duration, self.disturbance,
                        self.x0, self.integrator, self.recorder, self.sensor,
                        progress=progress, events=self.events)

    def metrics(self, res) -> dict:
        """The run's metrics with the scenario's ``[metrics]`` settings."""
        m = self.settings["metrics"]
        out = run_metrics(res, m["settle_time"], self.reference, m["residual_delay"],
                          m["settling_band"], m["tip_vibration"])
        out["substeps"] = res.substeps
        if "events" in res.info:        # payloads caught or released (flexarm.arm.capture)
            out["events"] = [dict(e) for e in res.info["events"]]
        if "payload" in res.info:       # the online estimate (flexarm.control.payload)
            pay = res.info["payload"]
            out["payload_estimate_kg"] = pay["final_kg"]
            out["payload_std_kg"] = pay["final_std_kg"]
            out["payload_out_of_range"] = pay["out_of_range"]
            if "adaptation" in pay:     # the plan it moved onto (control.payload_adaptation)
                out["payload_adaptation"] = dict(pay["adaptation"])
        if "controller_status" in res.info:    # a block controller's gate (control.faults)
            out["controller_status"] = dict(res.info["controller_status"])
        info = getattr(self.controller, "info", None)
        if info is not None and "friction_compensation" in info:
            # the motor friction's level the block estimated (flexarm.control.friction)
            out["friction_estimate_Nm"] = self.controller.friction_estimate
            stop = getattr(self.controller, "stop_status", None)
            if stop is not None:    # the planned stop's pulses (control.friction_stop)
                out["planned_stop"] = stop
        if info is not None:       # the rig's design: the derived settings of its rules
            for k in RIG_METRICS:
                out.setdefault(k, None)
            # the private entries are the design's working arrays, not its settings
            out["design"] = {k: v for k, v in info.items() if not k.startswith("_")}
        return out


def _reference(ref):
    typ = ref["type"]
    if typ == "sine":
        return Sine(ref["amplitude"], ref["frequency"], ref["phase"], ref["offset"])
    if typ == "quintic":
        return Quintic(ref["start"], ref["end"], ref["t0"], ref["move_duration"])
    if typ == "csv":
        return TableReference.from_csv(ref["file"])
    if typ == "sequence":
        return MoveSequence(*_sequence(ref))
    return NoReference()


def _sequence(ref):
    """(waypoints, move_durations, holds, t0) of a [reference] sequence: one duration or
    hold stands for all."""
    return (*sequence_legs(ref["waypoints"], ref["move_durations"], ref["holds"]),
            ref["t0"])


def _slow(typ, s, model, reference, Ts, limit):
    if typ == "smc":
        return SMC(model, reference, s["lambda"], s["gain"], s["boundary_layer"], Ts, limit)
    if typ == "fsmc":
        kw = dict(lam=s["lambda"], rho=s["rho"], defuzzification=s["defuzzification"],
                  interpretation=s["interpretation"], tnorm=s["tnorm"],
                  adaptation_rate=s["adaptation_rate"], rho_min=s["rho_min"],
                  rho_max=s["rho_max"], boundary_layer=s["boundary_layer"], sample_time=Ts,
                  torque_limit=limit, ds_filter=s["ds_filter"])
        gains = FuzzySMC.design_gains(s["lambda"], s["rho"], s["disturbance_bound"], s["xi"], Ts,
                                      s["defuzzification"], s["tnorm"], s.get("s_gain"))
        for k in ("input_gain_s", "input_gain_ds", "output_gain"):
            if s.get(k) is None:
                s[k] = gains[k]
            kw[k] = s[k]
        return FuzzySMC(model, reference, **kw)
    if typ == "pd":
        return PD(model, reference, s["kp"], s["kd"], s["feedforward"], Ts, limit)
    return ComputedTorque(model, reference, s["kp"], s["kd"], Ts, limit)


def _rig(c, ref, duration, cmodel, sensor):
    """The rig controller of flexarm.control.rig from [controller] and [reference]."""
    r = c["rig"]
    if ref["type"] == "sine":
        task = RigTask.sine(ref["amplitude"], ref["frequency"], duration, ref["phase"],
                            ref["offset"])
    elif ref["type"] == "sequence":
        w, md, hd, t0 = _sequence(ref)
        task = RigTask.sequence(w, md, hd, t0, duration)
    elif ref["type"] == "csv":
        table = TableReference.from_csv(ref["file"]).table
        task = RigTask.path(table[:, 0], table[:, 1], duration,
                            label=f"reference.file = {ref['file']!r}")
    else:
        task = RigTask.rest_to_rest(ref["start"], ref["end"], ref["t0"],
                                    ref["move_duration"], duration)
    rules = RigRules(sample_time=c["sample_time"], torque_limit=c["torque_limit"] or None,
                     dist_order=r["dist_order"], e_amplitude=r["disturbance_bound"],
                     e_frequency=r["disturbance_frequency"], link_noise=r["link_noise"],
                     robust_damping=r["robust_damping"],
                     filters=r["filters"], post_filter_noise=r["post_filter_noise"],
                     separation=r["separation"], integral=r["integral"],
                     internal_model=r["internal_model"], anti_windup=r["anti_windup"],
                     r=r["r"] or None,
                     payload_range=(None if r["payload_min"] is None
                                    else (r["payload_min"], r["payload_max"])),
                     payload_models=r["payload_models"], t_join=r["t_join"] or None,
                     reference_state=r["reference_state"], settle_time=r["settle_time"],
                     gear_range=(r["gear_min"], r["gear_max"]),
                     friction_max=r["friction_max"], identify_payload=r["identify_payload"],
                     adapt_payload=r["adapt_payload"],
                     adapt_refinement=r["adapt_refinement"],
                     stiffness_curve=(None if r["stiffness_curve"] == "linear"
                                      else tuple(r["stiffness_curve"])))
    controller, _ = rig_controller(cmodel, sensor, task, rules, c["feedback"], r["plan"])
    return controller


def _statespace(c, cmodel, sensor):
    """A user's discrete LTI controller (e.g. designed in python-control) from a .npz.

    The file holds ``A``, ``B``, ``C``, ``D`` and optionally ``dt`` (it must then be
    ``controller.sample_time``) and ``input_labels`` (the measurement channels, and an
    optional last ``"tau"``); see :meth:`flexarm.control.lti.LinearController.from_statespace`.
    """
    import control

    path = c["file"]
    try:
        with np.load(path, allow_pickle=False) as f:
            arrays = {k: f[k] for k in f.files}
    except (OSError, ValueError) as exc:
        raise ConfigError(f"controller.file = {path!r} cannot be read as a .npz: "
                          f"{exc}") from None
    missing = [k for k in ("A", "B", "C", "D") if k not in arrays]
    if missing:
        raise ConfigError(f"controller.file = {path!r} has no array {missing[0]!r}: it "
                          "needs A, B, C, D (and optionally dt, input_labels)")
    Ts = c["sample_time"]
    if "dt" in arrays and not math.isclose(float(arrays["dt"]), Ts, rel_tol=1e-9):
        raise ConfigError(f"controller.file's dt = {float(arrays['dt']):g} s differs from "
                          f"controller.sample_time = {Ts:g} s")
    try:
        A, B, C, D = (np.atleast_2d(np.asarray(arrays[k], float)) for k in "ABCD")
        labels = [str(v) for v in arrays["input_labels"]] if "input_labels" in arrays \
            else None
        sys = control.ss(A, B, C, D, Ts, inputs=labels)
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"controller.file = {path!r} is not a state space: "
                          f"{str(exc).splitlines()[0]}") from None
    return LinearController.from_statespace(sys, cmodel, sensor,
                                            torque_limit=c["torque_limit"] or None)


def build(settings: dict) -> Scenario:
    """Objects from resolved settings (fills the designed fuzzy gains into ``settings``)."""
    st = settings
    n = st["model"]["n_modes"]
    nl = st["model"]["nonlinearity"]
    model = ArmModel(ArmParameters(**st["arm"]), n, nl)
    cm = dict(st["controller"]["model"])
    cn, cnl = cm.pop("n_modes"), cm.pop("nonlinearity")
    cm_params = ArmParameters(**cm)
    cmodel = (model if (cm_params, cn, cnl) == (model.params, n, nl)
              else ArmModel(cm_params, cn, cnl))
    c = st["controller"]
    Ts = c["sample_time"]
    limit = c["torque_limit"] or None
    reference = _reference(st["reference"])
    if c["type"] == "none":
        controller = OpenLoop([0.0], [0.0], cmodel, Ts)
    elif c["type"] == "openloop":
        cols = read_csv_columns(c["torque_file"], "controller.torque_file", ("t", "tau"))
        controller = OpenLoop(cols["t"], cols["tau"], cmodel, Ts, limit)
    elif c["type"] in ("rig", "statespace"):
        controller = None       # after the sensors, below
    elif c["type"] == "composite":
        slow = _slow(c["slow_type"], c["slow"], cmodel, reference, Ts, None)
        f = c["fast"]
        if f["gain"] == "none":
            fast = None
        elif f["gain"] == "lqr":
            fast = FastFeedback.lqr(cmodel, f["Q"], f["R"], f["form"])
        elif f["gain"] == "dlqr":
            fast = FastFeedback.dlqr(cmodel, Ts, f["Q"], f["R"], f["form"])
        else:
            fast = FastFeedback.from_gain(cmodel, f["gain"])
        controller = Composite(slow, fast, limit)
    else:
        controller = _slow(c["type"], c, cmodel, reference, Ts, limit)
    sim = st["simulation"]
    drive = Drive(**st.get("drive", {}))
    plant = RigidPlant(model, drive) if sim["plant"] == "rigid" else FlexiblePlant(model, drive)
    d = st["disturbance"]
    disturbance = Disturbance(d["amplitude"], d["frequency"], d["phase"], d["offset"], d["entry"])
    x0 = model.rest_state(sim["theta_J0"])
    lay = model.layout
    x0[lay.dtheta_J] = sim["dtheta_J0"]
    x0[0] = sim["theta_M0"]
    x0[lay.dtheta_M] = sim["dtheta_M0"]
    if sim["q0"]:
        x0[lay.q] = sim["q0"]
    if sim["dq0"]:
        x0[lay.dq] = sim["dq0"]
    quant = sim["quantization"]
    if st["sensors"]["ideal"]:
        sensor = Sensor(tuple(quant) if len(quant) == 2 else (quant[0], quant[0]),
                        sim["noise_std"], sim["seed"])
    else:
        sensor = SensorSet.from_settings(st["sensors"])
    if c["type"] == "rig":
        controller = _rig(c, st["reference"], sim["duration"], cmodel, sensor)
    elif c["type"] == "statespace":
        controller = _statespace(c, cmodel, sensor)
    integrator = make_integrator(sim["integrator"] or default_integrator_name(nl, plant.rigid),
                                 sim["omega_h"])
    events = tuple(PayloadChange(e["time"], e["tip_mass"], e.get("tip_inertia"))
                   for e in st.get("events", []))
    return Scenario(st, model, cmodel, plant, controller, disturbance, integrator,
                    Recorder(sim["record_rate"]), sensor, sim["duration"], x0, events)


def load_scenario(path) -> Scenario:
    """Read, validate and build a scenario TOML file (relative paths from its folder)."""
    path = Path(path)
    raw = load_toml(path)
    return build(resolve(raw, path.parent))
