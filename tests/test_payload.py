"""Online payload identification (flexarm.control.payload, issue 23): the plant's payload
from the rig's strain gauge and accelerometer, against the family of beams under the
nominal plan, on rig_sine's run (n = 2, elastica, the rig's sensors at their defaults
with their noise and quantisation, E(t) on, the controller's model 0.2 kg)."""

from pathlib import Path

import numpy as np
import pytest

import flexarm as fa
from flexarm.control import rig
from flexarm.control.payload import (
    PayloadFamily,
    PayloadIdentifier,
    identify_payload,
    payload_family,
)
from flexarm.errors import ConfigError
from flexarm.io.tomlfile import load_toml
from flexarm.scenario import build, resolve

SCEN = Path(fa.__file__).resolve().parents[2] / "scenarios"
DURATION = 2.0


def _scenario(tip_mass):
    raw = load_toml(SCEN / "rig_sine.toml")
    raw["simulation"]["duration"] = DURATION
    raw.setdefault("arm", {})["tip_mass"] = tip_mass
    raw["controller"].setdefault("model", {})["tip_mass"] = 0.2
    return build(resolve(raw, SCEN))


@pytest.fixture(scope="module")
def family():
    s = _scenario(0.2)
    cm = s.controller_model
    task = rig.RigTask.sine(2.0, 1.0, DURATION)
    rules = rig.RigRules().for_model(cm)
    path = rig.rig_plan_path(cm, task, rules)
    return payload_family(cm, path, DURATION, 1e-3, s.sensor,
                          payload_range=rules.payload_range)


def test_the_family_spans_the_design_range_and_beyond(family):
    """13 payloads from 0.125 to 0.275 kg (the range 0.15-0.25 kg widened by a quarter
    of its span each side), one prediction per sample for each."""
    assert family.masses[0] == pytest.approx(0.125) and family.masses[-1] == pytest.approx(0.275)
    assert family.masses.size == 13 and family.design_range == pytest.approx((0.15, 0.25))
    assert family.z.shape == (13, round(DURATION / 1e-3) + 1, 2)


@pytest.mark.parametrize("m", [0.16, 0.21, 0.24])
def test_the_payload_is_identified_within_one_percent_by_two_seconds(family, m):
    """The issue's target: within 1 % of the plant's payload by t = 2 s, from the
    controller's 0.2 kg (measured: 0.2 % at 0.16 and 0.21 kg, 0.05 % at 0.24 kg; the
    members lie 12.5 g apart, so none of these is one of them).  The reported standard
    deviation is finite and positive, and the estimate stays in range."""
    res = _scenario(m).run()
    est, std, ident = identify_payload(family, res.z, 0.2)
    assert abs(est[-1] - m) <= 0.01 * m
    assert 0 < std[-1] < 0.01 * m
    assert not ident.out_of_range


def test_the_n2_family_identifies_the_payload_of_an_n4_plant(family):
    """The issue's n = 4 check, its limit within a factor of 2: 0.16 kg on an n = 4 plant
    within 2 % by t = 2 s against the n = 2 family (measured +0.21 %)."""
    raw = load_toml(SCEN / "rig_sine.toml")
    raw["simulation"]["duration"] = DURATION
    raw.setdefault("arm", {})["tip_mass"] = 0.16
    raw["model"]["n_modes"] = 4
    raw["controller"].setdefault("model", {})["tip_mass"] = 0.2
    res = build(resolve(raw, SCEN)).run()
    est, _, _ = identify_payload(family, res.z, 0.2)
    assert abs(est[-1] - 0.16) <= 0.02 * 0.16


def test_a_payload_beyond_the_range_is_reported_not_extrapolated(family):
    """0.3 kg, beyond the design's 0.25: the estimate holds at the family's edge and the
    identifier says it is out of range."""
    res = _scenario(0.3).run()
    est, _, ident = identify_payload(family, res.z, 0.2)
    assert ident.out_of_range
    assert est[-1] == pytest.approx(family.masses[-1])


def test_bad_settings_are_refused_in_one_line(family):
    for call, what in (
            (lambda: PayloadFamily(np.array([0.2, 0.1]), family.t, family.z[:2],
                                   family.channels, family.sigma), "increasing"),
            (lambda: PayloadFamily(family.masses, family.t, family.z[:3], family.channels,
                                   family.sigma), "shape"),
            (lambda: PayloadIdentifier(family, 0.5), "outside the family's range"),
            (lambda: payload_family(None, None, 1.0, 1e-3,
                                    fa.SensorSet.rig(kinds=("motor_encoder",
                                                            "joint_encoder")),
                                    payload_range=(0.1, 0.2)), "strain_gauge")):
        with pytest.raises(ConfigError) as err:
            call()
        assert "\n" not in str(err.value) and what in str(err.value)


@pytest.fixture(scope="module")
def identifying():
    """rig_sine told to identify its payload, on a 0.21 kg plant, and its run."""
    raw = load_toml(SCEN / "rig_sine.toml")
    raw["simulation"]["duration"] = DURATION
    raw.setdefault("arm", {})["tip_mass"] = 0.21
    raw["controller"].setdefault("model", {})["tip_mass"] = 0.2
    raw["controller"].setdefault("rig", {})["identify_payload"] = True
    s = build(resolve(raw, SCEN))
    return s, s.run()


def test_the_compiled_identifier_is_the_readable_one(family, identifying):
    """The identifier in the compiled block (controller.rig.identify_payload) follows
    PayloadIdentifier operation for operation: the same estimate at every sample (to
    1e-12 kg: numba's and numpy's arithmetic may round differently), recorded in the
    time series and in the metrics; the issue's 1 % by 2 s."""
    s, res = identifying
    est, std, _ = identify_payload(family, res.z, 0.2)
    ce, cs = s.controller.payload_history(res.z.shape[0])
    assert np.abs(ce - est).max() <= 1e-12 and np.abs(cs - std).max() <= 1e-12
    cols = res.columns()
    assert cols["payload_estimate_kg"].shape == cols["t"].shape
    m = s.metrics(res)
    assert abs(m["payload_estimate_kg"] - 0.21) <= 0.01 * 0.21
    assert m["payload_std_kg"] > 0 and m["payload_out_of_range"] is False
    assert m["design"]["payload_identification"]["family_kg"][0] == pytest.approx(0.125)


def test_step_from_python_gives_the_compiled_torques_and_estimates(identifying):
    """The contract with other simulators: step() on the recorded measurements gives
    every torque of the loop and the same payload estimate, bit for bit."""
    s, res = identifying
    ctrl = s.controller
    est = ctrl.payload_estimate
    ctrl.reset()
    for k in range(res.z.shape[0]):
        assert ctrl.step(k * 1e-3, res.z[k]) == res.tau[k]
    assert ctrl.payload_estimate == est


def test_identification_is_for_a_sine_task():
    raw = load_toml(SCEN / "rig_rest_to_rest.toml")
    raw["controller"].setdefault("rig", {})["identify_payload"] = True
    with pytest.raises(ConfigError, match="controller.rig.identify_payload = true is for a "
                       "sine task"):
        build(resolve(raw, SCEN))


def test_the_readme_example_runs():
    """README, "Python API": the payload identified, then caught, exactly as printed
    there; the estimate at 2 s within 1 % of 0.24 kg, the event a capture."""
    text = (SCEN.parent / "README.md").read_text()
    block = text.split("A payload the controller is not told")[1].split("```python")[1]
    env = {"fa": fa}
    exec(compile(block.split("```")[0], "README.md", "exec"), env)
    res = env["res"]
    est = res.info["payload"]["estimate_kg"][res.t <= 2.0][-1]
    assert abs(est - 0.24) <= 0.01 * 0.24
    assert res.info["events"][0]["kind"] == "capture"
