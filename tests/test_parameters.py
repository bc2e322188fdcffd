"""ArmParameters: Table I defaults (density corrected) and validation of every setting."""

from __future__ import annotations

import math

import pytest

import flexarm
from flexarm import TABLE_I, ArmModel, ArmParameters, ConfigError, clamped_mass_modes

# Table I of the paper, with the printed density typo read as aluminium (NOTES section 1).
TABLE_I_VALUES = {
    "length": 0.7,
    "thickness": 0.004,
    "width": 0.03,
    "density": 2700.0,
    "bending_stiffness": 11.36,
    "tip_mass": 0.2,
    "motor_inertia": 0.106e-4,
    "joint_inertia": 0.42e-4,
    "gear_stiffness": 7.5e3,
    "gear_ratio": 100.0,
}

# keys that must be strictly positive (zero makes the model singular) / may be zero
STRICT = ["length", "thickness", "width", "density", "bending_stiffness", "motor_inertia",
          "gear_stiffness", "gear_ratio"]
NON_NEGATIVE = ["tip_mass", "tip_inertia", "joint_inertia", "joint_damping", "motor_damping",
                "modal_damping"]
ALL_KEYS = STRICT + NON_NEGATIVE


def _one_line_naming(err: pytest.ExceptionInfo, key: str) -> str:
    msg = str(err.value)
    assert "\n" not in msg and "\r" not in msg, msg
    assert key in msg, msg
    return msg


# --- defaults -----------------------------------------------------------------------
def test_defaults_are_table_i():
    p = ArmParameters()
    for key, value in TABLE_I_VALUES.items():
        assert getattr(p, key) == value, key
    # quantities Table I does not give default to zero (the paper models no damping)
    assert p.tip_inertia == 0.0
    assert p.modal_damping == 0.0
    assert p.joint_damping == 0.0 and p.motor_damping == 0.0
    assert TABLE_I == p


def test_derived_quantities():
    p = TABLE_I
    # rho A = 2700 * 0.03 * 0.004; rounding of the products only (1e-12 relative)
    assert p.rho_a == pytest.approx(0.324, rel=1e-12)
    assert p.beam_mass == pytest.approx(0.2268, rel=1e-12)
    # 0.2 / 0.2268 = 0.881834...; the notes quote 4 digits
    assert abs(p.mass_ratio - 0.8818) < 5e-5
    # I0 = J_J + rho A L^3/3 + m_p L^2 = 0.1351 (NOTES section 4)
    assert abs(p.hub_inertia_rigid - 0.1351) < 5e-5
    assert p.hub_inertia_rigid == pytest.approx(
        0.42e-4 + 0.324 * 0.7**3 / 3 + 0.2 * 0.7**2, rel=1e-12)


def test_literal_density_typo_gives_absurd_mass_ratio():
    # NOTES section 1: reading 2.7e-4 literally as the density gives a mass ratio ~ 1e6
    # (as kg/m: ~1000), which the plausibility bound (payload <= 1000 link masses)
    # refuses, naming the tip mass.  The corrected value is O(1).
    with pytest.raises(ConfigError) as err:
        TABLE_I.replace(density=2.7e-4)
    _one_line_naming(err, "arm.tip_mass")
    assert 0.5 < TABLE_I.mass_ratio < 1.5


def test_round_trip_and_replace():
    p = TABLE_I.replace(tip_mass=0.5, modal_damping=(0.01, 0.02))
    assert p.tip_mass == 0.5 and p.modal_damping == (0.01, 0.02)
    assert ArmParameters.from_dict(p.to_dict()) == p
    assert p.damping_ratios(2) == (0.01, 0.02)
    assert TABLE_I.replace(modal_damping=0.03).damping_ratios(3) == (0.03, 0.03, 0.03)
    # ints are accepted and stored as floats
    q = TABLE_I.replace(gear_ratio=50)
    assert q.gear_ratio == 50.0 and isinstance(q.gear_ratio, float)


# --- validation -----------------------------------------------------------------------
@pytest.mark.parametrize("key", ALL_KEYS)
@pytest.mark.parametrize("bad", [-1.0, -1e-300, math.nan, math.inf, -math.inf, "0.1",
                                 "1\n2", None, True, False, [1.0]])
def test_bad_value_raises_one_line_config_error(key, bad):
    if key == "modal_damping" and isinstance(bad, list):
        bad = [-1.0]  # a list is allowed for modal_damping; its entries are checked
    with pytest.raises(ConfigError) as err:
        ArmParameters(**{key: bad})
    _one_line_naming(err, f"arm.{key}")


@pytest.mark.parametrize("key", STRICT)
def test_zero_not_allowed(key):
    with pytest.raises(ConfigError) as err:
        TABLE_I.replace(**{key: 0.0})
    _one_line_naming(err, f"arm.{key}")


@pytest.mark.parametrize("key", NON_NEGATIVE)
def test_zero_allowed(key):
    assert getattr(TABLE_I.replace(**{key: 0.0}), key) == 0.0


@pytest.mark.parametrize("key", ALL_KEYS)
def test_bad_value_through_from_dict(key):
    with pytest.raises(ConfigError) as err:
        ArmParameters.from_dict({key: -2.0})
    _one_line_naming(err, f"arm.{key}")


def test_unknown_key():
    with pytest.raises(ConfigError) as err:
        ArmParameters.from_dict({"tip_mas": 0.2})
    _one_line_naming(err, "arm.tip_mas")
    with pytest.raises(ConfigError) as err:
        TABLE_I.replace(lenght=1.0)
    _one_line_naming(err, "arm.lenght")
    with pytest.raises(ConfigError) as err:
        ArmParameters.from_dict([("length", 1.0)])
    _one_line_naming(err, "arm")


@pytest.mark.parametrize("zeta", [1.0, 1.5, -0.01])
def test_modal_damping_range(zeta):
    # the modal damping ratio must be in [0, 1): 1 is critical, the modal model assumes
    # under-damped modes
    with pytest.raises(ConfigError) as err:
        ArmParameters(modal_damping=zeta)
    _one_line_naming(err, "arm.modal_damping")
    with pytest.raises(ConfigError) as err:
        ArmParameters(modal_damping=[0.01, zeta])
    assert "arm.modal_damping[1]" in _one_line_naming(err, "arm.modal_damping")
    assert ArmParameters(modal_damping=0.999).modal_damping == 0.999


def test_modal_damping_list_length_mismatch():
    p = TABLE_I.replace(modal_damping=[0.01, 0.02, 0.03])
    with pytest.raises(ConfigError) as err:
        p.damping_ratios(2)
    msg = _one_line_naming(err, "arm.modal_damping")
    assert "model.n_modes" in msg
    # the model reports it too, at construction
    with pytest.raises(ConfigError) as err:
        ArmModel(p, 2)
    _one_line_naming(err, "arm.modal_damping")
    with pytest.raises(ConfigError) as err:
        ArmParameters(modal_damping=[])
    _one_line_naming(err, "arm.modal_damping")


@pytest.mark.parametrize("n", [0, 41, -1, 2.5, 2.0, "2", None, True])
def test_n_modes_out_of_range(n):
    assert flexarm.arm.modes.MAX_MODES == 40
    with pytest.raises(ConfigError) as err:
        clamped_mass_modes(TABLE_I, n)
    _one_line_naming(err, "model.n_modes")
    with pytest.raises(ConfigError) as err:
        ArmModel(TABLE_I, n)
    _one_line_naming(err, "model.n_modes")


def test_n_modes_limits_accepted():
    assert clamped_mass_modes(TABLE_I, 1).n == 1
    assert clamped_mass_modes(TABLE_I, 40).n == 40


def test_bad_nonlinearity():
    with pytest.raises(ConfigError) as err:
        ArmModel(TABLE_I, 2, "quadratic")
    _one_line_naming(err, "model.nonlinearity")


def test_config_error_is_value_error():
    # callers may catch ValueError; the CLI catches FlexarmError
    assert issubclass(ConfigError, ValueError)
    assert issubclass(ConfigError, flexarm.FlexarmError)


@pytest.mark.parametrize("changes, key, bound", [
    ({"length": 1e9}, "arm.length", "<= 50"),
    ({"tip_mass": 1e6}, "arm.tip_mass", "1000 x its link's mass"),
    ({"thickness": 0.1}, "arm.thickness", "1/10 of its length"),
])
def test_implausible_arms_are_refused_naming_the_setting_and_its_bound(changes, key, bound):
    """The plausibility bounds of docs/model.md, "Plausible arms": one line, the
    setting, the bound; Table I and the issue-21 family (up to 1 m, 0.5 kg) are far
    inside them."""
    with pytest.raises(ConfigError) as err:
        TABLE_I.replace(**changes)
    _one_line_naming(err, key)
    assert bound in str(err.value)
    TABLE_I.replace(length=1.0, tip_mass=0.5)


def test_the_controller_models_errors_name_its_table():
    """A bad value under [controller.model] is reported as controller.model.<key>."""
    with pytest.raises(ConfigError) as err:
        ArmParameters.from_dict({"tip_mass": math.nan}, "controller.model")
    _one_line_naming(err, "controller.model.tip_mass")


def test_a_plant_too_fast_for_the_sample_rate_is_refused_before_the_run():
    """More than 2,000 integrator substeps per sample (a link so stiff and short that its
    clamped modes pass 1e6 rad/s) is refused in one line naming the mode count."""
    stiff = ArmModel(TABLE_I.replace(length=0.05, thickness=0.004, bending_stiffness=1e4),
                     8)
    ctrl = flexarm.OpenLoop([0.0], [0.0], stiff)
    with pytest.raises(ConfigError) as err:
        flexarm.simulate(flexarm.FlexiblePlant(stiff), ctrl, 0.01)
    _one_line_naming(err, "model.n_modes")
