"""``flexarm reproduce``, section 6: the paper's task on the rig (issue 12).

Reads the one quick reproduce run of tests/conftest.py.  The new design's numbers are held
to the issue's nominal targets; the other rows are comparisons and only have to be there.
"""

import math
import tomllib

import pytest

from flexarm.arm import NONLINEARITIES
from flexarm.reproduce.rig import RIG_ROWS

# one quick reproduce (about 80 s on a fresh machine): make test-long runs it natively and
# make test-portable on numba's generic target, so make test leaves it out
pytestmark = pytest.mark.long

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
    assert st["design"]["sine"]["new_design"]["feedback"] == "servo"
    assert st["design"]["sine"]["rig_lqg"]["feedback"] == "lqg"
    assert st["design"]["rest_to_rest"]["new_design"]["feedback"] == "lqg"


def test_rig_off_nominal_table_holds_the_move_and_sine_targets(quick_reproduce):
    """The off-nominal table: the move with the closed-loop plan meets 0.02 mm and 0.002
    deg at every plant payload (measured <= 0.009 mm, 0.0004 deg), where the open-loop
    plan misses at 0.15 kg (0.34 mm); the new design's sine (the servo) meets 0.005 deg at
    every payload (measured <= 0.0034 deg over 5 s), where the LQG's column misses at the
    ends (0.23 / 0.34 deg) and is reported as it is."""
    out, m = quick_reproduce
    p = m["rig"]["payloads"]
    assert p["tip_mass_kg"] == [0.15, 0.175, 0.2, 0.225, 0.25]
    assert max(p["move_closed_loop_residual_tip_mm"]) <= 0.02
    assert max(p["move_closed_loop_hub_error_deg"]) <= 0.002
    assert p["move_open_loop_residual_tip_mm"][0] > 0.02
    sine, lqg = p["sine_max_abs_error_deg"], p["sine_lqg_max_abs_error_deg"]
    assert sine[2] <= 0.002 and max(sine) <= 0.005
    assert lqg[2] <= 0.002 and min(lqg[0], lqg[-1]) > 0.005
    section = (out / "report.md").read_text().split("### Off the nominal payload")[1]
    assert "| 0.15 |" in section and "](rig_payloads.png)" in section
    assert (out / "rig_payloads.png").stat().st_size > 1000


DRIVE_KEYS = ("drive.sine.max_abs_error_deg", "drive.rest_to_rest.residual_tip_mm",
              "drive.rest_to_rest.hub_error_deg")


@pytest.mark.parametrize("key", DRIVE_KEYS)
def test_drive_keys_exist_and_are_finite(quick_reproduce, key):
    """Section 7's headline keys (issue 22): the new design, compensated, on the whole
    size-17 drive; finite (what they are is docs/rig.md's, not yet the issue's targets)."""
    _, m = quick_reproduce
    v = _get(m, key)
    assert isinstance(v, float) and math.isfinite(v), (key, v)


def test_drive_section_compensation_meets_the_sine_target(quick_reproduce):
    """The servo's sine on F_c = 0.03 N m, told friction_max, within 0.002 deg; not
    compensated it is not; the frictionless runs are unchanged by the compensation
    within 20 %; the report has the section and its figure."""
    out, m = quick_reproduce
    t = m["drive"]["table"]
    servo = t["friction_0.03"]["servo"]
    assert servo["compensated"]["max_abs_error_deg"] <= 0.002
    assert servo["plain"]["max_abs_error_deg"] > 0.002
    for ckey in ("servo", "lqg_move"):
        row = t["linear"][ckey]
        k = "max_abs_error_deg" if ckey == "servo" else "hub_error_deg"
        assert row["compensated"][k] <= 1.2 * row["plain"][k]
    report = (out / "report.md").read_text()
    assert "## 7. The paper's task on a real harmonic drive" in report
    assert (out / "drive_sine_error.png").stat().st_size > 0


PAYLOAD_KEYS = ("payload.sine.max_abs_error_deg", "payload.sine.tip_vibration_mm",
                "payload.capture.max_abs_error_deg")


@pytest.mark.parametrize("key", PAYLOAD_KEYS)
def test_payload_keys_exist_and_are_finite(quick_reproduce, key):
    """Section 8's keys (issue 23): the adaptive design on other payloads and through a
    capture; finite (the quick run's 2 s are not the targets' window: the long tests
    check those, tests/test_payload_adaptation.py)."""
    _, m = quick_reproduce
    v = _get(m, key)
    assert isinstance(v, float) and math.isfinite(v), (key, v)


def test_payload_section_identifies_within_one_percent(quick_reproduce):
    """The estimate at 2 s within 1 % of every plant's payload (issue 23's target), none
    out of range; the report has the section, its table and its figure."""
    out, m = quick_reproduce
    assert m["payload"]["sine"]["max_estimate_error_at_2s_pct"] <= 1.0
    assert not any(r["out_of_range"] for r in m["payload"]["table"])
    # adapted at every payload, and the beam far closer to its orbit than without
    pay = m["payload"]
    for r, b in zip(pay["table"], pay["table_without_adaptation"], strict=True):
        assert r["adaptation"] == "adapted"
        if r["tip_mass_kg"] != 0.2:
            assert r["tip_vibration_mm"] < 0.1 * b["tip_vibration_mm"], r
    report = (out / "report.md").read_text()
    assert "## 8. The payload the arm is handed" in report and "| 0.15 |" in report
    assert (out / "payload_estimate.png").stat().st_size > 1000
