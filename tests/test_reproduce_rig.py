"""``flexarm reproduce``, section 6: the paper's task on the rig (issue 12).

Reads the one quick reproduce run of tests/conftest.py.  The new design's numbers are held
to the issue's nominal targets; the other rows are comparisons and only have to be there.
"""

import math
import tomllib

import pytest

from flexarm.arm import NONLINEARITIES
from flexarm.reproduce.rig import RIG_ROWS

KEYS = ("rig.sine.max_abs_error_deg", "rig.sine.tip_vibration_mm", "rig.sine.torque_tv_per_s",
        "rig.sine.max_abs_torque_Nm", "rig.rest_to_rest.residual_tip_mm",
        "rig.rest_to_rest.hub_error_deg", "rig.rest_to_rest.torque_tv_per_s",
        "rig.rest_to_rest.max_abs_torque_Nm")


def _get(m, key):
    node = m
    for part in key.split("."):
        assert part in node, key
        node = node[part]
    return node


@pytest.mark.parametrize("key", KEYS)
def test_rig_keys_exist_and_are_finite(quick_reproduce, key):
    _, m = quick_reproduce
    v = _get(m, key)
    assert isinstance(v, float) and math.isfinite(v), (key, v)


def test_rig_new_design_meets_the_nominal_targets(quick_reproduce):
    _, m = quick_reproduce
    sine, move = m["rig"]["sine"], m["rig"]["rest_to_rest"]
    assert sine["status"] == move["status"] == "ok"
    assert sine["max_abs_error_deg"] <= 0.002
    assert sine["tip_vibration_mm"] <= 0.05
    assert sine["max_abs_torque_Nm"] <= 0.5
    assert sine["torque_tv_per_s"] <= 30.0
    assert move["residual_tip_mm"] <= 0.02
    assert move["hub_error_deg"] <= 0.002
    assert move["torque_tv_per_s"] <= 30.0


def test_rig_table_rows_settings_and_figures(quick_reproduce):
    out, m = quick_reproduce
    for task in ("sine", "rest_to_rest"):
        for key, _, reads in RIG_ROWS:
            assert m["rig"][task][key]["reads"] == reads
    default = NONLINEARITIES[0]          # the feedforward's model: the default link model
    assert m["rig"]["controller_model"]["nonlinearity"] == default
    report = (out / "report.md").read_text()
    section = report[report.index("## 6. The paper's task on the rig"):]
    assert "idealisation" in section and f"`{default}` n = 2" in section
    for _, label, _ in RIG_ROWS:
        assert label in section
    for fig in ("rig_sine_error.png", "rig_rest_to_rest_error.png",
                "rig_rest_to_rest_tip.png"):
        assert f"]({fig})" in section and (out / fig).stat().st_size > 1000
    st = tomllib.loads((out / "settings.toml").read_text())["rig"]
    assert st["sensors"]["channels"] == ["motor_encoder", "joint_encoder", "strain_gauge",
                                         "accelerometer"]
    assert st["sensors"]["joint_encoder"]["counts_per_rev"] == 2**20
    assert st["rules"]["torque_limit"] == 1.91 and st["tasks"]["sine"]["kind"] == "sine"
    assert st["design"]["sine"]["new_design"]["feedback"] == "lqg"
