"""The rig controllers' friction compensation (flexarm.control.friction): the compiled
level estimator against ordinary least squares, the block's step() against the compiled
loop bit for bit, the sine's targets on the drive's friction told only a bound (issue 22),
and the bad settings."""

import numpy as np
import pytest

import flexarm as fa
from flexarm.arm import SensorSet
from flexarm.arm.drive import Drive
from flexarm.control import kernel as ck
from flexarm.control.friction import friction_direction
from flexarm.control.rig import RigRules, RigTask, design_rig
from flexarm.errors import ConfigError
from flexarm.sim import run_metrics

P = fa.TABLE_I
MODEL = fa.ArmModel(P, 2)
RIG = SensorSet.rig()
TS = 1e-3


def _fresh(fmax=0.03, lam=1.0, omega=1.0, p0=1e6, p0e=1e6):
    gpar = np.zeros(ck.GP_SIZE)
    gpar[ck.GP_FMAX], gpar[ck.GP_FLAMBDA], gpar[ck.GP_FOMEGA] = fmax, lam, omega
    gpar[ck.GP_FP0], gpar[ck.GP_FP0E] = p0, p0e
    st = np.zeros(ck.ST_SIZE)
    ck.friction_reset(gpar, st)
    return gpar, st


def test_the_level_estimator_is_least_squares():
    """Without forgetting and with a vague start, the compiled recursion is the least
    squares fit of y on (s, sin wt, cos wt) (relative 1e-6: the start's weight, 1e-6 of
    the data's); the level in use is clipped to [0, friction_max]."""
    rng = np.random.default_rng(7)
    t = np.arange(3000) * TS
    s = np.tanh(np.cos(2 * np.pi * t) / 0.05)
    y = 0.021 * s - 0.048 * np.sin(t + 0.3) + 1e-4 * rng.standard_normal(t.size)
    gpar, st = _fresh()
    for tk, sk, yk in zip(t, s, y, strict=True):
        ck.friction_update(tk, sk, yk, gpar, st, gpar[ck.GP_FLAMBDA])
    X = np.column_stack([s, np.sin(t), np.cos(t)])
    ls = np.linalg.lstsq(X, y, rcond=None)[0]
    np.testing.assert_allclose(st[ck.ST_FTH:ck.ST_FTH + 3], ls, rtol=1e-6, atol=1e-9)
    assert st[ck.ST_FHAT] == pytest.approx(0.021, rel=0.01)
    gpar, st = _fresh(fmax=0.01)
    for tk, sk, yk in zip(t, s, y, strict=True):
        ck.friction_update(tk, sk, yk, gpar, st, gpar[ck.GP_FLAMBDA])
    assert st[ck.ST_FHAT] == 0.01


def test_the_direction_switches_within_a_few_samples():
    """s = tanh(v / v_w), v_w the plan's largest speed change per sample: +-1 on the
    motion, 0 at rest, and past 0.76 two samples after a reversal."""
    t = np.arange(2001) * TS
    v = 1000 * np.sin(2 * np.pi * t)
    s = friction_direction(v, TS)
    assert np.abs(s).max() <= 1.0 and s[250] == pytest.approx(1.0)
    assert abs(s[500]) < 1e-9 and abs(s[502]) > 0.76
    assert not np.any(friction_direction(np.zeros(10), TS))


@pytest.fixture(scope="module")
def servo():
    """rig_sine's servo told friction_max = 0.03 N m, and a run on F_c = 0.02 N m."""
    task = RigTask.sine(duration=5.0)
    ctrl, info = design_rig(MODEL, RIG, task, RigRules(friction_max=0.03), "servo")
    plant = fa.FlexiblePlant(MODEL, Drive(coulomb_friction=0.02, static_friction=0.03))
    dist = fa.Disturbance(amplitude=20.0, frequency=1.0, entry="acceleration")
    return ctrl, info, plant, dist


def test_step_from_python_gives_the_compiled_torques_with_compensation(servo):
    """The friction estimate and feedforward are in the compiled block: step() on the
    recorded measurements gives every torque of the loop, bit for bit."""
    ctrl, _, plant, dist = servo
    res = fa.simulate(plant, ctrl, 0.6, dist, sensor=RIG)
    est = ctrl.friction_estimate
    ctrl.reset()
    for k in range(res.z.shape[0]):
        assert ctrl.step(k * TS, res.z[k]) == res.tau[k]
    assert ctrl.friction_estimate == est and np.isfinite(est)


@pytest.mark.long
@pytest.mark.parametrize("fc", [0.0, 0.01, 0.02, 0.03])
def test_the_sine_meets_its_targets_on_motor_friction(servo, fc):
    """Issue 22's sine targets: motor friction F_c (static 1.5 F_c, Stribeck 1 rad/s),
    the servo told only friction_max = 0.03: hub error <= 0.002 deg over [1, 5] s and
    torque TV <= 30 N m/s; at F_c = 0 within 20 % of the uncompensated design's error
    (measured: 0.00017, 0.00065, 0.0012, 0.0019 deg, TV about 1 N m/s; the estimate within
    0.1 % of F_c at 5 s).  The remainder at 0.03 is the Stribeck hump at the reversals,
    F_s - F_c, which the feedforward does not model."""
    ctrl, _, _, dist = servo
    drive = Drive(coulomb_friction=fc, static_friction=1.5 * fc) if fc else Drive()
    res = fa.simulate(fa.FlexiblePlant(MODEL, drive), ctrl, 5.0, dist, sensor=RIG)
    assert res.success
    win = res.t >= 1.0
    err = np.degrees(np.abs(res.y[win, 1] - res.ref[win, 0])).max()
    tv = np.abs(np.diff(res.tau[:-1])).sum() / 5.0
    assert err <= 0.002 and tv <= 30.0
    assert ctrl.friction_estimate == pytest.approx(fc, abs=0.002 * 0.03)
    if fc == 0.0:
        plain, _ = design_rig(MODEL, RIG, RigTask.sine(duration=5.0), RigRules(), "servo")
        r0 = fa.simulate(fa.FlexiblePlant(MODEL), plain, 5.0, dist, sensor=RIG)
        e0 = np.degrees(np.abs(r0.y[win, 1] - r0.ref[win, 0])).max()
        assert err <= 1.2 * e0


@pytest.mark.long
def test_the_n2_design_on_an_n4_plant_with_friction(servo):
    """The n = 2 design on the n = 4 plant at F_c = 0.03 N m: within twice the target,
    0.004 deg (measured 0.0018)."""
    ctrl, _, _, dist = servo
    plant = fa.FlexiblePlant(fa.ArmModel(P, 4),
                             Drive(coulomb_friction=0.03, static_friction=0.045))
    res = fa.simulate(plant, ctrl, 5.0, dist, sensor=RIG)
    win = res.t >= 1.0
    assert np.degrees(np.abs(res.y[win, 1] - res.ref[win, 0])).max() <= 0.004


@pytest.mark.parametrize("fmax", [-0.01, 2.0, float("nan")])
def test_a_bad_friction_bound_is_refused_in_one_line(fmax):
    with pytest.raises(ConfigError) as err:
        RigRules(friction_max=fmax)
    assert "controller.rig.friction_max" in str(err.value) and "\n" not in str(err.value)


def test_a_scenario_tells_the_bound_and_reports_the_estimate():
    """[controller.rig] friction_max reaches the design; the shipped drive scenario
    resolves with the size-17 preset; the metrics carry the estimate."""
    from pathlib import Path

    from flexarm.io.tomlfile import load_toml
    from flexarm.scenario import resolve

    scen = Path(fa.__file__).resolve().parents[2] / "scenarios"
    st = resolve(load_toml(scen / "rig_sine_drive.toml"), scen)
    assert st["controller"]["rig"]["friction_max"] == 0.03
    assert st["drive"]["static_friction"] == pytest.approx(0.034)
    raw = load_toml(scen / "rig_sine_drive.toml")
    raw["controller"]["rig"]["friction_max"] = -1.0
    with pytest.raises(ConfigError, match="controller.rig.friction_max"):
        resolve(raw, scen)


@pytest.fixture(scope="module")
def move():
    """rig_rest_to_rest's LQG (closed-loop plan) told friction_max = 0.03 N m."""
    from flexarm.sim.closed_loop_plan import rig_controller

    # the design of rig_rest_to_rest's own task (a move's tables hold its rest, so a run
    # may go on past it)
    task = RigTask.rest_to_rest(0.0, 1.0, 0.0, 1.0, 3.5)
    ctrl, _ = rig_controller(MODEL, RIG, task, RigRules(friction_max=0.03), "lqg")
    return ctrl, fa.Disturbance(amplitude=20.0, frequency=1.0, entry="acceleration")


def _hub(res, a, b):
    w = (res.t >= a) & (res.t <= b)
    return np.degrees(np.abs(res.y[w, 1] - res.ref[w, 0])).max()


def test_step_from_python_gives_the_compiled_torques_when_stuck(move):
    """The stuck motor's rule and the planned stop are in the compiled block too: step()
    on the recorded measurements of a move on friction, through its stop and its pulses,
    gives every torque of the loop, bit for bit, and the same samples spent stuck and the
    same pulses."""
    ctrl, dist = move
    plant = fa.FlexiblePlant(MODEL, Drive(coulomb_friction=0.01, static_ratio=1.5))
    res = fa.simulate(plant, ctrl, 1.6, dist, sensor=RIG)
    stuck, stop = ctrl.stuck_samples, ctrl.stop_status
    assert stuck > 100                      # it stopped at 1.0 s and stuck
    assert stop["pulses"] > 0 and stop["rounds"] >= 1
    ctrl.reset()
    for k in range(res.z.shape[0]):
        assert ctrl.step(k * TS, res.z[k]) == res.tau[k]
    assert ctrl.stuck_samples == stuck and ctrl.stop_status == stop


@pytest.mark.long
@pytest.mark.parametrize("fc", [0.01, 0.02, 0.03])
def test_the_move_does_not_hunt_at_rest(move, fc):
    """Issue 22's 21.5 s run (the move, then a 20 s hold) on motor friction F_c: no limit
    cycle, no hunting.  The last 4 s are within the move's targets, hub <= 0.001 deg and
    tip <= 0.01 mm (measured 0.00008, 0.00005, 0.00012 deg and 0.0033, 0.0024, 0.0049
    mm), and the torque barely moves there (TV under 0.2 N m/s; the cycle that the
    disturbance estimator made before had 2 N m/s and the hub swinging +-0.3 deg;
    measured 0.03 N m/s)."""
    ctrl, dist = move
    plant = fa.FlexiblePlant(MODEL, Drive(coulomb_friction=fc, static_ratio=1.5))
    res = fa.simulate(plant, ctrl, 21.5, dist, sensor=RIG)
    assert res.success
    w = res.t >= 17.5
    assert _hub(res, 17.5, 21.5) <= 0.001
    assert np.abs(res.u_tip[w]).max() * 1e3 <= 0.01
    assert np.abs(np.diff(res.tau[w][:-1])).sum() / 4.0 <= 0.2


@pytest.mark.long
@pytest.mark.parametrize("fc", [0.01, 0.02, 0.03])
def test_the_move_meets_its_targets_on_motor_friction(move, fc):
    """Issue 22's move targets on friction: hub <= 0.001 deg and residual tip <= 0.01 mm
    over [1.5, 3.5] s, the LQG told only friction_max = 0.03 N m.  The planned stop
    (flexarm.control.friction_stop) steps the stuck motor onto its target and leaves the
    beam at rest: measured 0.00018, 0.00024, 0.00040 deg and 0.0048, 0.0047, 0.0076 mm
    (without it 0.0042-0.0059 deg and 0.066-0.15 mm).  The residual depends on the
    sensors' noise: over seeds 0-5, 17 of the 18 runs were under 0.01 mm (docs/rig.md)."""
    ctrl, dist = move
    plant = fa.FlexiblePlant(MODEL, Drive(coulomb_friction=fc, static_ratio=1.5))
    res = fa.simulate(plant, ctrl, 3.5, dist, sensor=RIG)
    m = run_metrics(res, 1.0, ctrl.reference)
    assert m["hub_error_deg"] <= 0.001 and m["residual_tip_mm"] <= 0.01
    assert ctrl.stop_status["pulses"] > 0


@pytest.mark.long
@pytest.mark.parametrize("fc", [0.01, 0.03])
def test_the_n2_move_on_an_n4_plant_with_friction(move, fc):
    """The n = 2 design's move on the n = 4 plant on friction: within twice the targets,
    0.002 deg and 0.02 mm (measured 0.00027 / 0.00043 deg and 0.011 / 0.014 mm; the
    plant's modes at 614 and 1267 rad/s, which the stop's observer does not know, ring
    in the accelerometer after each pulse)."""
    ctrl, dist = move
    plant = fa.FlexiblePlant(fa.ArmModel(P, 4),
                             Drive(coulomb_friction=fc, static_ratio=1.5))
    m = run_metrics(fa.simulate(plant, ctrl, 3.5, dist, sensor=RIG), 1.0, ctrl.reference)
    assert m["hub_error_deg"] <= 0.002 and m["residual_tip_mm"] <= 0.02


@pytest.mark.long
def test_the_frictionless_move_is_unchanged_by_the_compensation(move):
    """On the ideal drive the compensated move is today's within 20 %: hub error and
    residual tip over [1.5, 3.5] s (measured 0.00027 against 0.00039 deg, 0.0033 against
    0.0029 mm: the disturbance then follows the fitted E(t) whenever the motor stands
    still, and the integral keeps running, since the fit finds no friction)."""
    from flexarm.sim.closed_loop_plan import rig_controller

    ctrl, dist = move
    task = RigTask.rest_to_rest(0.0, 1.0, 0.0, 1.0, 3.5)
    plain, _ = rig_controller(MODEL, RIG, task, RigRules(), "lqg")
    m = [run_metrics(fa.simulate(fa.FlexiblePlant(MODEL), c, 3.5, dist, sensor=RIG), 1.0,
                        c.reference) for c in (ctrl, plain)]
    assert m[0]["hub_error_deg"] <= 1.2 * m[1]["hub_error_deg"]
    assert m[0]["residual_tip_mm"] <= 1.2 * m[1]["residual_tip_mm"]
    assert ctrl.stop_status["pulses"] == 0      # the fit finds no friction to stop on


@pytest.mark.long
@pytest.mark.parametrize("fc", [0.01, 0.03])
def test_each_rest_of_a_sequence_gets_its_planned_stop(fc):
    """A sequence on friction (0, 1, 0.4, 1.2 rad, 1 s moves, 0.5 s holds), the LQG told
    friction_max = 0.03: the stop arms at every rest, and after the last move the
    targets hold, 0.001 deg and 0.01 mm (measured 0.00036 / 0.00073 deg and 0.0067 /
    0.0086 mm; without the stop 0.0049 / 0.0079 deg and 0.064 / 0.11 mm)."""
    from flexarm.sim.closed_loop_plan import rig_controller

    task = RigTask.sequence([0.0, 1.0, 0.4, 1.2], 1.0, 0.5)
    ctrl, _ = rig_controller(MODEL, RIG, task, RigRules(friction_max=0.03), "lqg")
    dist = fa.Disturbance(amplitude=20.0, frequency=1.0, entry="acceleration")
    plant = fa.FlexiblePlant(MODEL, Drive(coulomb_friction=fc, static_ratio=1.5))
    res = fa.simulate(plant, ctrl, task.duration, dist, sensor=RIG)
    m = run_metrics(res, 1.0, ctrl.reference)
    assert m["hub_error_deg"] <= 0.001 and m["residual_tip_mm"] <= 0.01
    # every rest stepped its motor: more pulses than one rest's two rounds can make
    assert ctrl.stop_status["pulses"] > 2 * 7
