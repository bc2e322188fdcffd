"""The harmonic drive's torque-twist law (flexarm.arm.drive): the stiffness curve against
the catalogue's own formula, the compiled law against the readable one, energy
conservation of the undamped plant on the drive (which checks the potential, the
soft zone and the transmission error's coupling to the motor at once), the fixed-step
loop against DOP853, and the bad settings."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import flexarm as fa
from flexarm.arm import kernel as pk
from flexarm.arm.drive import ARCMIN, Drive
from flexarm.errors import ConfigError

P = fa.TABLE_I
#: the size-17 drive's static law alone (plant.rhs, which solve_ivp integrates, has no
#: friction memory)
STATIC = dict(coulomb_friction=0.0, static_friction=0.0, hysteresis_loss=0.0)


def _twist_of_torque(T, d):
    """The catalogue's eqs. 68.1-68.4: the twist of a torque T >= 0."""
    K1, K2, K3, T1, T2 = d.K1, d.K2, d.K3, d.T1, d.T2
    if T <= T1:
        return T / K1
    if T <= T2:
        return T1 / K1 + (T - T1) / K2
    return T1 / K1 + (T2 - T1) / K2 + (T - T2) / K3


def test_the_three_segment_curve_is_the_catalogues_formula_inverted():
    """T(phi(T)) = T at torques across the three segments (to rounding), odd in the
    twist; the size-17 defaults are the manual's table."""
    d = Drive.size_17(lost_motion=0.0, transmission_error=0.0)
    assert (d.K1, d.K2, d.K3, d.T1, d.T2) == (1.0e4, 1.4e4, 1.6e4, 3.9, 12.0)
    for T in (0.0, 1.0, 3.9, 5.0, 12.0, 20.0, 40.0):
        phi = _twist_of_torque(T, d)
        assert d.torque(phi, P.gear_stiffness) == pytest.approx(T, rel=1e-12, abs=1e-12)
        assert d.torque(-phi, P.gear_stiffness) == pytest.approx(-T, rel=1e-12, abs=1e-12)


def test_the_potential_is_the_integral_of_the_torque():
    """V(delta) against the trapezoid integral of T on a fine grid (relative 1e-6: the
    rule's error at 2e5 points over the kinks), with and without the soft zone."""
    for d in (Drive.size_17(transmission_error=0.0), Drive.size_17(lost_motion=0.0)):
        x = np.linspace(0.0, 4e-3, 200001)
        T = d.torque(x, P.gear_stiffness)
        V = np.concatenate([[0.0], np.cumsum(0.5 * (T[1:] + T[:-1]) * np.diff(x))])
        Vd = d.potential(x, P.gear_stiffness)
        assert np.abs(Vd - V).max() <= 1e-6 * V.max()
        assert np.allclose(d.potential(-x, P.gear_stiffness), Vd)


def test_the_soft_zone_is_smooth_and_loses_a_quarter_width():
    """The lost-motion law is C^1 at the contact (the stiffness grows from 0 to K1 over
    the zone) and beyond it the twist is a/2 = w/4 more than the curve's."""
    d = Drive.size_17(transmission_error=0.0)
    a = 0.5 * d.lost_motion * ARCMIN
    h = 1e-9 * a
    k_in = (d.torque(a, P.gear_stiffness) - d.torque(a - h, P.gear_stiffness)) / h
    k_out = (d.torque(a + h, P.gear_stiffness) - d.torque(a, P.gear_stiffness)) / h
    assert k_in == pytest.approx(d.K1, rel=1e-5) and k_out == pytest.approx(d.K1, rel=1e-5)
    assert d.torque(1e-3 * a, P.gear_stiffness) < 1e-5 * d.K1 * a
    T = 5.0
    assert d.torque(_twist_of_torque(T, d) + 0.5 * a, P.gear_stiffness) == pytest.approx(T)


def test_the_compiled_law_is_the_readable_one():
    """drive_torque in the kernel against Drive.torque over the three segments and the
    soft zone (to rounding)."""
    d = Drive.size_17()
    sp = np.zeros(pk.SP_SIZE)
    sp[pk.SP_DRIVE:pk.SP_SIZE] = d.kernel(P)
    for delta in np.linspace(-3e-3, 3e-3, 601):
        T, k = pk.drive_law(delta, sp)
        assert T == pytest.approx(float(d.torque(delta, P.gear_stiffness)), rel=1e-13,
                                  abs=1e-12)
        # the tangent against one-sided differences, where the two sides agree (not at
        # a kink); 1e-4 relative: the differences' truncation at h = 1e-10 rad
        h = 1e-10
        up = float(d.torque(delta + h, P.gear_stiffness) - T) / h
        down = float(T - d.torque(delta - h, P.gear_stiffness)) / h
        if abs(up - down) <= 1e-3 * max(abs(up), 1.0):
            assert k == pytest.approx(0.5 * (up + down), rel=1e-4, abs=1e-2)


def _undamped(drive):
    model = fa.ArmModel(P.replace(modal_damping=0.0), 2)
    return model, fa.FlexiblePlant(model, drive)


@pytest.mark.long
def test_the_undamped_plant_on_the_drive_conserves_its_energy():
    """No torque, no damping, the motor started 0.25 rad round (a 2.5 mrad twist: the gear
    mode rings through all three segments and the soft zone, and the motor turns with a
    5 arcmin transmission error): over 20 ms of DOP853 at rtol 1e-12, T + V is constant
    to 1e-7 of the initial energy (measured 2e-9: DOP853 loses order at the curve's
    kinks; the ideal spring keeps 1e-11).  The same run scored with the first segment's
    potential alone, 1/2 K1 delta^2, swings by more than 1 %: the bound tells a wrong
    potential, soft zone or coupling of the error to the motor from the integrator's
    own error."""
    model, plant = _undamped(Drive.size_17(transmission_error=5.0, **STATIC))
    x0 = model.rest_state(0.0)
    x0[0] = 0.25
    x0[2] = 1e-3
    E0 = plant.energy(x0)
    sol = solve_ivp(lambda t, x: plant.rhs(t, x, 0.0), (0.0, 0.02), x0, method="DOP853",
                    rtol=1e-12, atol=1e-15, t_eval=np.linspace(0, 0.02, 41))
    assert sol.success
    E = np.array([plant.energy(x) for x in sol.y.T])
    assert np.abs(E - E0).max() <= 1e-7 * E0
    d = plant.drive
    wrong = []
    for x in sol.y.T:
        e, _ = d.error(x[0])
        delta = x[0] / P.gear_ratio + e - x[1]
        wrong.append(plant.energy(x) - d.potential(delta, P.gear_stiffness)
                     + 0.5 * d.K1 * delta**2)
    assert np.ptp(wrong) > 0.01 * E0


@pytest.mark.long
def test_the_loop_on_the_drive_follows_dop853():
    """The compiled loop (ETD4, its linear part frozen at K1) on the size-17 drive under
    a torque pulse against DOP853 on the same right-hand side: the hub within 1 % of its
    swing and the twist within 2 % of its range (measured 6e-5 and 0.5 %: ETD4 freezes
    the law's tangent at each sample, so only its change within a sample is explicit;
    frozen at K1 instead the hub was 0.5 % off after 0.2 s and 65 % after 0.4 s)."""
    model = fa.ArmModel(P, 2)
    plant = fa.FlexiblePlant(model, Drive.size_17(**STATIC))
    t = np.array([0.0, 0.05, 0.1])
    ctrl = fa.OpenLoop(t, np.array([0.3, -0.3, 0.0]), model)
    res = fa.simulate(plant, ctrl, 0.4)
    assert res.success

    def tau(tt):
        return 0.3 if tt < 0.05 else (-0.3 if tt < 0.1 else 0.0)

    ref = np.empty_like(res.y)
    x = model.rest_state()
    ref[0] = x
    for i in range(1, len(res.t)):
        held = tau(res.t[i - 1])            # the torque held over this sample
        sol = solve_ivp(lambda tt, xx, u=held: plant.rhs(tt, xx, u),
                        (res.t[i - 1], res.t[i]), x, method="DOP853", rtol=1e-10, atol=1e-13)
        x = sol.y[:, -1]
        ref[i] = x
    hub = np.abs(res.y[:, 1] - ref[:, 1]).max() / np.abs(ref[:, 1]).max()
    tw = res.y[:, 0] / P.gear_ratio - res.y[:, 1]
    tw_ref = ref[:, 0] / P.gear_ratio - ref[:, 1]
    assert hub <= 0.01
    assert np.abs(tw - tw_ref).max() <= 0.02 * np.ptp(tw_ref)


def test_the_ideal_drive_is_todays_plant_bit_for_bit():
    """Drive() changes nothing: the same loop, to the bit."""
    model = fa.ArmModel(P, 2)
    ctrl = fa.OpenLoop([0.0, 0.05], [0.2, 0.0], model)
    a = fa.simulate(fa.FlexiblePlant(model), ctrl, 0.2)
    b = fa.simulate(fa.FlexiblePlant(model, Drive()), ctrl, 0.2)
    np.testing.assert_array_equal(a.y, b.y)


@pytest.mark.parametrize("changes, key", [
    ({"K1": 2e4}, "drive.K1, K2, K3"),
    ({"T1": 12.0}, "drive.T1, T2"),
    ({"lost_motion": 61.0}, "drive.lost_motion"),
    ({"transmission_error": -1.0}, "drive.transmission_error"),
    ({"stiffness_curve": "cubic"}, "drive.stiffness_curve"),
])
def test_bad_drive_settings_are_refused_in_one_line(changes, key):
    with pytest.raises(ConfigError) as err:
        Drive.size_17(**changes)
    msg = str(err.value)
    assert "\n" not in msg and key in msg
    assert math.isfinite(Drive.size_17().K3)


def test_a_scenarios_drive_table():
    """[drive] in a scenario: the preset, a key changed, the settings written back in
    full; an unknown key is refused in one line."""
    from pathlib import Path

    from flexarm.io.tomlfile import load_toml
    from flexarm.scenario import build, resolve

    scen = Path(fa.__file__).resolve().parents[2] / "scenarios"
    raw = load_toml(scen / "rig_rest_to_rest.toml")
    raw["drive"] = {"preset": "size_17", "lost_motion": 0.5}
    st = resolve(raw, scen)
    assert st["drive"]["K3"] == 1.6e4 and st["drive"]["lost_motion"] == 0.5
    raw["drive"] = {"backlash": 1.0}
    with pytest.raises(ConfigError, match="drive.backlash is not a drive setting"):
        resolve(raw, scen)
    raw.pop("drive")
    assert build(resolve(raw, scen)).plant.drive.ideal


def test_the_rig_feedforward_is_told_the_drives_nominal_curve():
    """controller.rig.stiffness_curve: by default the [drive] table's catalogue curve
    ("drive"), written back as its five numbers, so that settings.toml reruns alike;
    "linear" keeps the model's spring; a list is checked like a drive's curve.  A sweep
    over drive.* keeps the nominal curve with the nominal design; --redesign does not.
    Bad values are refused in one line naming the setting."""
    from pathlib import Path

    from flexarm.io.tomlfile import load_toml
    from flexarm.scenario import resolve
    from flexarm.sweep.plan import plan_sweep

    scen = Path(fa.__file__).resolve().parents[2] / "scenarios"
    raw = load_toml(scen / "rig_sine.toml")
    assert resolve(raw, scen)["controller"]["rig"]["stiffness_curve"] == "linear"
    raw["drive"] = {"preset": "size_17"}
    st = resolve(raw, scen)
    curve = [1.0e4, 1.4e4, 1.6e4, 3.9, 12.0]
    assert st["controller"]["rig"]["stiffness_curve"] == curve
    raw["controller"].setdefault("rig", {})["stiffness_curve"] = curve
    assert resolve(raw, scen)["controller"]["rig"]["stiffness_curve"] == curve
    raw["controller"]["rig"]["stiffness_curve"] = "linear"
    assert resolve(raw, scen)["controller"]["rig"]["stiffness_curve"] == "linear"
    for bad, what in (("cubic", "is not allowed"), ([1.0, 2.0], "is not allowed"),
                      ([2e4, 1e4, 1.6e4, 3.9, 12.0], "K1, K2, K3"),
                      ([1e4, 1.4e4, 1.6e4, 12.0, 3.9], "T1, T2")):
        raw["controller"]["rig"]["stiffness_curve"] = bad
        with pytest.raises(ConfigError) as err:
            resolve(raw, scen)
        msg = str(err.value)
        assert "\n" not in msg and "controller.rig.stiffness_curve" in msg and what in msg
    path = scen / "rig_sine_drive.toml"
    for redesign, K2 in ((False, 1.4e4), (True, 1.5e4)):
        plan = plan_sweep(path, ["drive.K2=1.2e4:1.5e4:2"], redesign=redesign)
        point = resolve(plan.point_raw(plan.params(1)), scen)
        assert point["drive"]["K2"] == 1.5e4
        assert point["controller"]["rig"]["stiffness_curve"][1] == K2
