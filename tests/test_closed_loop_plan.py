"""The rest-to-rest path chosen on the closed loop (flexarm.sim.closed_loop_plan): the
off-nominal payload targets it was built for, its design residuals against the open-loop
plan's, the coefficient round trip through design_rig, the settle clause of the link-noise
rule, and the errors of its settings."""

import numpy as np
import pytest

import flexarm as fa
from flexarm.arm import SensorSet
from flexarm.control import analysis
from flexarm.control.rig import RigRules, RigTask, design_rig
from flexarm.scenario import build, resolve
from flexarm.sim.closed_loop_plan import closed_loop_plan, lobatto_payloads, rig_controller
from flexarm.sim.metrics import run_metrics

P = fa.TABLE_I
E = fa.Disturbance(20.0, 1.0, entry="acceleration")
TASK = RigTask.rest_to_rest(duration=3.5)


@pytest.fixture(scope="module")
def model():
    return fa.ArmModel(P, 2)


@pytest.fixture(scope="module")
def planned(model):
    return closed_loop_plan(model, SensorSet.rig(), TASK)


def test_lobatto_nodes_hold_the_ends_and_are_symmetric():
    p = lobatto_payloads(0.15, 0.25, 5)
    assert p[0] == pytest.approx(0.15) and p[-1] == pytest.approx(0.25)
    assert np.allclose(p + p[::-1], 0.4) and np.all(np.diff(p) > 0)
    assert lobatto_payloads(0.15, 0.25, 1) == pytest.approx([0.2])


@pytest.mark.parametrize("mass", [0.15, 0.2, 0.25])
def test_the_closed_loop_plan_meets_the_move_targets_across_the_payload_range(planned, mass):
    """Issue 12's rest-to-rest targets (residual tip 0.02 mm and hub error 0.002 deg from
    0.5 s after the move; torque TV 30 N m/s) on the n = 2 plant with rig sensors (noise,
    quantisation, seed 0) and E(t), the controller designed for 0.2 kg.  The open-loop
    plan missed them at the range ends (0.03 mm at 0.25 kg before the settle clause,
    0.3 mm at 0.15 kg after it); measured 0.006 / 0.002 / 0.008 mm, hub <= 0.0004 deg.
    The bound leaves 2x on the worst end: the noise draw moves these by ~10%."""
    ctrl, _ = planned
    pl = fa.FlexiblePlant(fa.ArmModel(P.replace(tip_mass=mass), 2))
    res = fa.simulate(pl, ctrl, TASK.duration, E)
    m = run_metrics(res, 1.0, ctrl.reference)
    assert res.success
    assert m["residual_tip_mm"] <= 0.02 and m["hub_error_deg"] <= 0.002
    assert m["torque_tv_per_s"] <= 30 and m["max_abs_torque_Nm"] <= 1.91


def test_the_design_residual_is_the_open_loop_plans_worst_cut_twentyfold(planned):
    """The quiet design runs (no E, no sensor noise) on the five Lobatto payloads: the
    open-loop plan is exact on the nominal 0.2 kg (7e-9 m) and leaves 0.34 mm at 0.15 kg;
    the closed-loop plan trades the nominal's exactness for the worst case, measured
    1.5e-6 m everywhere (200x less at the worst, 13x under the 0.02 mm target)."""
    _, info = planned
    closed = np.array(info["plan_closed_loop_residual_tip_m"])
    open_ = np.array(info["plan_open_loop_residual_tip_m"])
    assert info["plan"] == "closed_loop" and len(closed) == 5
    assert closed[[0, -1]].max() < open_[[0, -1]].min()
    assert closed.max() * 20 < open_.max() and closed.max() < 5e-6
    # a step was taken, and the runs are whole evaluations of the five payloads: the
    # open-loop start, the 20-column Jacobian, then at least the accepted step
    assert info["plan_closed_loop_iterations"] >= 1
    runs = info["plan_closed_loop_runs"]
    assert runs % 5 == 0 and runs >= 5 * (1 + 20 + info["plan_closed_loop_iterations"])


def test_design_rig_rebuilds_its_own_tables_from_its_own_coefficients(model):
    """design_rig(coefficients=c) with the open-loop plan's own c reproduces that plan's
    torque table to rounding: the rebuild path is the plan's, not a second one."""
    sensors = SensorSet.rig()
    ctrl, info = design_rig(model, sensors, TASK)
    again, info2 = design_rig(model, sensors, TASK, coefficients=info["plan_coefficients"])
    for a, b in ((ctrl.feedforward.tau, again.feedforward.tau),
                 (ctrl.feedforward.z, again.feedforward.z)):
        assert a.shape == b.shape
        assert np.allclose(a, b, rtol=0, atol=1e-12 * np.abs(a).max())
    assert info2["plan_coefficients"] == pytest.approx(info["plan_coefficients"])


def test_bad_coefficients_and_a_sine_are_refused_in_one_line(model):
    sensors = SensorSet.rig()
    _, info = design_rig(model, sensors, TASK)
    n = len(info["plan_coefficients"])
    msg = "coefficients: {} values given; allowed: {} finite"
    with pytest.raises(fa.ConfigError, match=msg.format(n - 1, n)):
        design_rig(model, sensors, TASK, coefficients=np.zeros(n - 1))
    with pytest.raises(fa.ConfigError, match=msg.format(n, n)):
        design_rig(model, sensors, TASK, coefficients=np.full(n, np.nan))
    with pytest.raises(fa.ConfigError, match="plan = 'closed_loop' is for a move"):
        closed_loop_plan(model, sensors, RigTask.sine())
    with pytest.raises(fa.ConfigError, match="plan = 'x' is not allowed"):
        rig_controller(model, sensors, TASK, plan="x")


def test_the_scenario_plan_setting_is_checked_and_reaches_the_controller():
    raw = {"controller": {"type": "rig", "rig": {"plan": "x"}}, "reference": {"type": "sine"},
           "sensors": {}}
    with pytest.raises(fa.ConfigError, match=r"controller.rig.plan = 'x' is not allowed"):
        resolve(raw)
    raw["controller"]["rig"] = {"settle_time": 11.0}
    with pytest.raises(fa.ConfigError,
                       match=r"rig.settle_time = 11 is out of range: allowed 0.01 to 10"):
        resolve(raw)
    raw["controller"]["rig"] = {"plan": "open_loop"}
    raw["reference"] = {"type": "quintic", "start": 0.0, "end": 1.0, "move_duration": 1.0}
    st = resolve(raw)
    assert st["controller"]["rig"]["plan"] == "open_loop"
    assert build(st).controller.info["plan"] == "open_loop"


def test_the_settle_clause_makes_the_band_modes_decay_on_the_end_plants(planned):
    """The robust link-noise rule's settle clause: for a move, every closed-loop pole of
    the end plants (0.15 and 0.25 kg, modal damping 0.001) with 0.5 omega_1 <= |s| <=
    62.3 rad/s (the regulator's band) decays at 1/settle_time = 2 /s or faster, so what
    the move leaves in the loop is gone by the residual window."""
    ctrl, _ = planned
    rules = RigRules()
    for m in (0.15, 0.25):
        pe = fa.ArmModel(P.replace(tip_mass=m, modal_damping=0.001), 2)
        _, z, _ = analysis.measured_closed_loop(ctrl, pe)
        s = np.log(z.astype(complex)) / 1e-3
        w1 = pe.chain_frequencies()[0]
        band = (np.abs(s) >= 0.5 * w1) & (np.abs(s) <= 62.3)
        assert band.any()
        assert np.all(-s[band].real >= 1.0 / rules.settle_time - 1e-6)
    with pytest.raises(fa.ConfigError, match=r"settle_time = 0.0 is out of range: allowed 0.01"):
        RigRules(settle_time=0.0)


def test_the_plan_is_kept_on_disk_keyed_by_its_inputs(model, monkeypatch, tmp_path):
    """A second design in a fresh process reads the coefficients back (the same to the
    bit); other inputs, a corrupt file and FLEXARM_CACHE_DIR=off are misses."""
    from flexarm import _design_cache
    from flexarm.sim import closed_loop_plan as clp

    monkeypatch.setenv("FLEXARM_CACHE_DIR", str(tmp_path))
    sensors, pays = SensorSet.rig(), (0.2,)
    clp._solve.cache_clear()
    _, first = closed_loop_plan(model, sensors, TASK, payloads=pays, max_iter=1)
    files = list(tmp_path.rglob("closed_loop_plan-*.json"))
    assert first["plan_cache"] == "computed" and len(files) == 1
    assert files[0].parent.name == _design_cache.code_hash()
    clp._solve.cache_clear()                      # as a new process would be
    _, again = closed_loop_plan(model, sensors, TASK, payloads=pays, max_iter=1)
    assert again["plan_cache"] == "hit"
    assert again["plan_coefficients"] == first["plan_coefficients"]
    files[0].write_text("{not json")
    clp._solve.cache_clear()
    _, third = closed_loop_plan(model, sensors, TASK, payloads=pays, max_iter=1)
    assert third["plan_cache"] == "computed"
    assert third["plan_coefficients"] == first["plan_coefficients"]
    monkeypatch.setenv("FLEXARM_CACHE_DIR", "off")
    assert _design_cache.folder() is None
    assert _design_cache.load("closed_loop_plan", "x") is None
    clp._solve.cache_clear()


def test_flexarm_simulate_says_what_the_plan_cost(tmp_path, capsys):
    """The line flexarm simulate prints about the plan, read as numbers, not digits: an
    iterative search's last bits differ between CPUs (issue 24).  The closed-loop plan's
    worst design-run residual is under a quarter of the 0.02 mm target (measured
    1.2e-6 m) and below the open-loop plan's (measured 1.8e-4 m)."""
    import re

    from flexarm.cli import main

    scen = fa.__file__.rsplit("/src/", 1)[0] + "/scenarios/rig_rest_to_rest.toml"
    assert main(["simulate", scen, "--out", str(tmp_path / "run")]) == 0
    out = capsys.readouterr().out
    assert out.startswith("the move's path, planned on the closed loop: ")
    assert ("read from the design cache" in out) or ("runs; kept in the design cache" in out)
    m = re.search(r"; worst design-run tip residual ([0-9.e+-]+) m, open-loop plan "
                  r"([0-9.e+-]+) m\n", out)
    assert m is not None
    closed, opened = float(m[1]), float(m[2])
    assert 0 < closed < 5e-6 and closed < opened


@pytest.mark.long
def test_the_move_then_20_s_of_hold_on_an_n8_plant_does_not_grow(model, planned):
    """Issue 12's many-mode target: the n = 2 design on an n = 8 plant with modal damping
    0.001, E(t) on, rig sensors: the move, then 20 s at 1 rad.  Per 4 s block from 1.5 s
    the hub error, the torque TV and the tip do not grow: the last two blocks stay within
    1.5x of the first two, and every block under the targets (measured with the
    minimum-jerk plan: tip 3.4 / 4.0 / 5.3 / 3.6 / 3.8 um, hub <= 0.0004 deg, TV 0.027-0.034
    N m/s).  Not within 1.5x of the first block alone, as before: at a few um the tip is
    the sensors' noise and E(t) through the loop, and two plans that differ only in the
    last bits of their search moved the middle block from under 5.1 to 5.3-5.6 um, with
    no trend; a growing mode shows at the end.  The 21.5 s task reuses the 3.5 s one's
    plan (its duration is not part of the plan), so this costs only its own run (~10 s)."""
    ctrl, info = closed_loop_plan(model, SensorSet.rig(), RigTask.rest_to_rest(duration=21.5))
    assert info["plan_coefficients"] == planned[1]["plan_coefficients"]
    pl = fa.FlexiblePlant(fa.ArmModel(P.replace(modal_damping=0.001), 8))
    res = fa.simulate(pl, ctrl, 21.5, E)
    assert res.success
    t, e, tau, tip = res.t[:-1], np.degrees(res.error[:-1]), res.tau[:-1], res.u_tip[:-1]
    blocks = []
    for b0 in np.arange(1.5, 21.5 - 1e-9, 4.0):
        w = (t >= b0) & (t < b0 + 4.0)
        blocks.append((np.abs(e[w]).max(), np.abs(np.diff(tau[w])).sum() / 4.0,
                       np.abs(tip[w]).max()))
    blocks = np.array(blocks)
    assert np.all(blocks[-2:].max(axis=0) <= 1.5 * blocks[:2].max(axis=0))
    assert blocks[:, 0].max() <= 0.002 and blocks[:, 1].max() <= 30
    assert blocks[:, 2].max() <= 0.02e-3
