"""The design rules of flexarm.design_flexible, and what they achieve on the full plant.

The rest-to-rest criteria are the controller issue's (>= 20 dB less residual tip vibration
than the same slow law alone, hub error <= 0.05 deg after settling); the design's settings
come from the rules in the module docstring, which do not look at simulated results.
"""

from pathlib import Path

import numpy as np
import pytest

import flexarm as fa
from flexarm.control.analysis import sampled_closed_loop
from flexarm.scenario import load_scenario
from flexarm.sim import run_metrics

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def model():
    return fa.ArmModel(n_modes=2)


@pytest.fixture(scope="module")
def design(model):
    return fa.design_flexible(model)


def test_rules(model, design):
    w1 = model.chain_frequencies(motor_locked=True)[0]
    assert design.lam == pytest.approx(w1 / 2) and design.s_gain == design.lam
    assert design.ds_filter == pytest.approx(w1)
    # R: the first candidate with a stable loop, all smaller ones unstable
    Rs = sorted(design.radii)
    assert design.R == Rs[-1] and design.radii[design.R] < 1.0
    assert all(design.radii[R] >= 1.0 for R in Rs[:-1])
    # the recorded radius is the loop's
    c = design.composite(model)
    assert np.abs(sampled_closed_loop(model, c)[1]).max() == pytest.approx(
        design.radii[design.R], rel=1e-9)


def test_bad_separation(model):
    with pytest.raises(fa.ConfigError, match="design.separation"):
        fa.design_flexible(model, separation=1.0)


def test_no_stable_candidate_is_reported_not_raised(model):
    d = fa.design_flexible(model, R_candidates=[1e2])
    assert d.R is None and not d.stable and d.radii[1e2] > 1.0
    with pytest.raises(fa.ConfigError, match="no candidate R"):
        d.fast(model)


def test_scenario_file_holds_the_designed_values(design):
    sc = load_scenario(ROOT / "scenarios" / "retuned_flexible_composite.toml")
    s = sc.settings["controller"]
    assert s["slow"]["lambda"] == pytest.approx(design.lam, rel=1e-12)
    assert s["slow"]["s_gain"] == pytest.approx(design.s_gain, rel=1e-12)
    assert s["slow"]["ds_filter"] == pytest.approx(design.ds_filter, rel=1e-12)
    assert s["fast"]["R"] == design.R and s["torque_limit"] == design.torque_limit
    np.testing.assert_allclose(sc.controller.fast.gain_physical,
                               design.fast(sc.controller_model).gain_physical, rtol=1e-12)


@pytest.fixture(scope="module")
def rest_to_rest(model, design):
    ref = fa.Quintic(0.0, 1.0, 0.0, 1.0)
    out = {}
    for key, fast in (("composite", True), ("slow_only", False)):
        res = fa.simulate(fa.FlexiblePlant(model), design.composite(model, ref, fast), 4.0)
        assert res.success
        out[key] = run_metrics(res, 1.0, ref)["rest_to_rest"]
    return out


def test_rest_to_rest_vibration_reduction(rest_to_rest):
    c, s = rest_to_rest["composite"], rest_to_rest["slow_only"]
    assert c["window_ok"]
    assert 20 * np.log10(s["residual_tip_mm"] / c["residual_tip_mm"]) >= 20.0


def test_rest_to_rest_hub_error(rest_to_rest):
    assert rest_to_rest["composite"]["hub_error_deg"] <= 0.05
