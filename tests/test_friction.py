"""The drive's friction and hysteresis (flexarm.arm.friction, flexarm.arm.drive): the
LuGre element against its own equations, the compiled element against the readable one,
stiction that sticks and breaks away at the static torque, a spin that stops and stays
stopped, the flexspline's hysteresis loop against its closed-form area and the
catalogue's loss, and the compiled loop against an independent stiff reference (Radau on
the readable model with the bristles as states) whose friction work is the energy the
undamped plant loses."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import flexarm as fa
from flexarm.arm import kernel as pk
from flexarm.arm.drive import ARCMIN, Drive
from flexarm.arm.friction import LuGre, relax, tangent
from flexarm.errors import ConfigError

P = fa.TABLE_I.replace(modal_damping=0.0)
EL = LuGre(coulomb=0.02, static=0.03, stribeck_velocity=1.0, viscous=1e-5, stiffness=30.0,
           damping=0.018)


def test_steady_sliding_is_the_stribeck_curve():
    """Held at a constant velocity, the bristle settles where dz/dt = 0 and the torque is
    g(v) sign(v) + sigma_2 v (to rounding)."""
    for v in (-50.0, -1.0, -0.1, 0.3, 2.0, 100.0):
        z = relax(EL, 0.0, v, 10.0)           # 10 s: thousands of relaxation times
        assert float(EL.rate(z, v)) == pytest.approx(0.0, abs=1e-12)
        assert float(EL.torque(z, v)) == pytest.approx(float(EL.steady(v)), rel=1e-12)
    # the curve starts at the static torque and falls to the Coulomb level
    assert float(EL.g(0.0)) == EL.static
    assert float(EL.g(10.0)) == pytest.approx(EL.coulomb, rel=1e-12)


def test_the_frozen_velocity_solution_is_exact():
    """relax() against solve_ivp of dz/dt = v - sigma_0 |v| z / g(v) at a frozen v
    (rtol 1e-11: the reference's own error), from a relaxed and a reversed bristle."""
    for z0, v, tau in ((0.0, 0.5, 2e-4), (1e-3, -3.0, 1e-3), (-5e-4, 1e-6, 1e-3),
                       (2e-4, 40.0, 3e-4)):
        sol = solve_ivp(lambda t, z, v=v: [float(EL.rate(z[0], v))], (0, tau), [z0],
                        method="Radau", rtol=1e-11, atol=1e-16)
        assert relax(EL, z0, v, tau) == pytest.approx(sol.y[0, -1], rel=1e-8, abs=1e-14)


def test_the_tangent_is_the_derivative_along_the_motion():
    """dF/dtheta = sigma_0 dz/dtheta = sigma_0 (1 - sign(v) sigma_0 z / g): a small step
    along the motion at frozen v (relative 1e-5, the difference's truncation), also
    beyond 2 sigma_0 (a bristle at the static level when g has fallen to near F_c)."""
    for z, v in ((0.0, 0.2), (5e-4, 2.0), (-8e-4, 1.5), (9e-4, -0.7)):
        h = 1e-9
        dz = relax(EL, z, v, h / abs(v)) - z          # the shaft turned by h sign(v)
        assert EL.stiffness * dz / math.copysign(h, v) == pytest.approx(tangent(EL, z, v),
                                                                          rel=1e-5)


def test_the_compiled_element_is_the_readable_one():
    """lugre_relax, lugre_torque and lugre_tangent of the kernel against the readable
    element, to rounding."""
    sp = np.zeros(pk.SP_SIZE)
    sp[pk.SP_FM:pk.SP_FM + 6] = EL.kernel()
    for z0, v, tau in ((0.0, 0.5, 2e-4), (1e-3, -3.0, 1e-3), (-5e-4, 1e-7, 1e-3)):
        z = relax(EL, z0, v, tau)
        assert pk.lugre_relax(pk.SP_FM, sp, z0, v, tau) == pytest.approx(z, rel=1e-13,
                                                                         abs=1e-18)
        # at the stage: relaxed at the mean of the start's velocity and the stage's
        zs = relax(EL, z0, 0.5 * (0.1 + v), tau)
        assert pk.lugre_torque(pk.SP_FM, sp, z0, 0.1, v, tau) == pytest.approx(
            float(EL.torque(zs, v)), rel=1e-12, abs=1e-15)
        assert pk.lugre_tangent(pk.SP_FM, sp, z0, v) == pytest.approx(
            tangent(EL, z0, v), rel=1e-13)


def _ramp(model, u0, t_ramp=0.5):
    t = np.linspace(0.0, t_ramp, 501)
    return fa.OpenLoop(np.append(t, t_ramp + 1e-3), np.append(u0 * t / t_ramp, u0), model)


def test_stiction_sticks_and_breaks_away_at_the_static_torque():
    """The motor on LuGre friction (F_c 0.02, F_s 0.03 N m), the arm free: a torque ramped
    to 80 % of F_s and held turns the motor by at most 2 pre-sliding deflections
    (F_s / sigma_0 = 1 mrad; measured 1.6: LuGre creeps towards its breakaway) and it
    stays put: less than 0.1 of one more over the next 0.5 s (measured 0.017).  Ramped
    to 105 % it breaks away: the motor is at > 10 rad within 1 s (measured 65 rad)."""
    model = fa.ArmModel(P, 2)
    drive = Drive(coulomb_friction=0.02, static_friction=0.03)
    pre = drive.static_friction / drive.friction_elements(P)[0].stiffness
    res = fa.simulate(fa.FlexiblePlant(model, drive), _ramp(model, 0.8 * 0.03), 1.0)
    i = np.searchsorted(res.t, 0.5)
    assert abs(res.y[i, 0]) <= 2 * pre
    assert abs(res.y[-1, 0] - res.y[i, 0]) <= 0.1 * pre
    res = fa.simulate(fa.FlexiblePlant(model, drive), _ramp(model, 1.05 * 0.03), 1.0)
    assert res.y[-1, 0] > 10.0


def test_a_spin_stops_and_stays_stopped():
    """The motor spun by 0.06 N m for 50 ms, then left: friction stops it, and with the
    undamped beam still ringing it creeps by less than one pre-sliding deflection over
    the last second (measured 0.3 of one)."""
    model = fa.ArmModel(P, 2)
    drive = Drive(coulomb_friction=0.02, static_friction=0.03)
    pre = drive.static_friction / drive.friction_elements(P)[0].stiffness
    res = fa.simulate(fa.FlexiblePlant(model, drive),
                      fa.OpenLoop([0.0, 0.05], [0.06, 0.0], model), 2.0)
    assert res.success
    i = np.searchsorted(res.t, 1.0)
    assert np.abs(res.y[:i, 0]).max() > 1.0            # it did spin
    assert abs(res.y[-1, 0] - res.y[i, 0]) <= pre


def test_the_hysteresis_loop_has_the_catalogues_width_and_its_area():
    """The flexspline's Dahl element (T_h = K1 loss / 2, stiffness K1) with the curve's
    first segment, cycled quasi-statically over +-delta_0 (the reference: solve_ivp of
    the element's own equation):

    * the loop's area is 4 T_h (delta_0 - tanh(u delta_0) / u), u = sigma_h / T_h, the
      closed form of the Dahl loop (relative 1e-5: the trapezoid rule and the dense
      output);
    * its width at zero torque, after a load of 12 N m (the catalogue measures after
      its rated torque), is the catalogue's hysteresis loss, 1 arcmin, within the
      element's distance from its limit at the crossing, 2 e^-(u (delta_0 - w/2)) =
      1.4e-3 (bound 3e-3)."""
    d = Drive.size_17(lost_motion=0.0, transmission_error=0.0, coulomb_friction=0.0,
                      static_friction=0.0)
    _, _, h = d.friction_elements(P)
    K1 = d.K1
    Th = h.static
    assert Th == pytest.approx(0.5 * K1 * ARCMIN)
    d0 = 12.0 / K1                # the twist of a 12 N m load on the first segment
    w = 2 * np.pi
    # three cycles; the last is the steady loop (the start's memory has decayed by e^-33);
    # not stiff: the element relaxes at u |d delta/dt| <= 52 /s here
    sol = solve_ivp(lambda t, z: [float(h.rate(z[0], d0 * w * np.cos(w * t)))],
                    (0.0, 3.0), [0.0], method="DOP853", rtol=1e-12, atol=1e-16,
                    dense_output=True)
    t = np.linspace(2.0, 3.0, 400001)
    delta = d0 * np.sin(w * t)
    Thys = h.stiffness * sol.sol(t)[0]
    area = abs(np.trapezoid(Thys, delta))
    u = h.stiffness / Th
    assert area == pytest.approx(4 * Th * (d0 - math.tanh(u * d0) / u), rel=1e-5)
    T = K1 * delta + Thys
    cross = np.where(np.diff(np.sign(T)) != 0)[0]
    zeros = [delta[i] - T[i] * (delta[i + 1] - delta[i]) / (T[i + 1] - T[i]) for i in cross]
    width = max(zeros) - min(zeros)
    assert width <= ARCMIN and width == pytest.approx(ARCMIN, rel=3e-3)


def test_etd4_on_hysteresis_in_closed_loop_agrees_with_rk4():
    """The servo's sine on 1 arcmin of hysteresis, integrated by ETD4 at its substep rule
    (10 per ms: HYSTERESIS_OMEGA_H) and by RK4 at omega h <= 0.1 (53 per ms).  The loop
    keeps a small oscillation at 80-90 Hz on the hysteresis element, whose phase differs
    between integrators but whose amplitude converges (ETD4 at 8, 10, 48 substeps: 4.8,
    5.4, 5.9e-4 deg; RK4 at 53: 5.5e-4): the two max hub errors over [1, 2] s agree
    within 25 %, and both are below 0.001 deg.  ETD4 at 3 substeps, before the rule, made
    a numerical limit cycle of 0.0077 deg."""
    from pathlib import Path

    from flexarm.io.tomlfile import load_toml
    from flexarm.scenario import build, resolve

    scen = Path(fa.__file__).resolve().parents[2] / "scenarios"
    err = {}
    for integ in ("etd4", "rk4"):
        raw = load_toml(scen / "rig_sine.toml")
        raw["drive"] = {"hysteresis_loss": 1.0}
        raw["simulation"].update(duration=2.0, integrator=integ,
                                 omega_h=0.5 if integ == "etd4" else 0.1)
        s = build(resolve(raw, scen))
        res = s.run()
        assert res.status == 0
        assert res.substeps == (10 if integ == "etd4" else 53)
        err[integ] = np.degrees(np.abs(res.error[res.t >= 1.0])).max()
    assert max(err.values()) < 1e-3
    assert err["etd4"] == pytest.approx(err["rk4"], rel=0.25)


@pytest.mark.long
def test_the_loop_follows_a_stiff_reference_and_friction_work_is_the_energy_lost():
    """Motor friction, output friction and hysteresis on the undamped plant (linear
    spring), the torque pulsed both ways: the compiled loop (ETD4, the bristles relaxed
    exactly, their springs in the frozen linear part) against Radau on the readable
    model with the bristles as states.

    * The reference's energy balance: T + V plus the work of the three elements is
      constant to 1e-7 of the energy put in (its own error; measured 1.5e-14);
    * the loop's hub within 1 % of its swing and its motor rate within 2 % of its range
      (measured 3e-5 and 8e-6);
    * the energy the loop's plant loses after the last pulse is the reference's friction
      work over that time within 1 % (measured 1e-5)."""
    model = fa.ArmModel(P, 2)
    drive = Drive(coulomb_friction=0.02, static_friction=0.03, joint_coulomb_friction=0.5,
                  joint_static_friction=0.6, hysteresis_loss=1.0, viscous_friction=1e-5)
    plant = fa.FlexiblePlant(model, drive)
    t_sw = np.array([0.0, 0.05, 0.1, 0.15])
    u_sw = np.array([0.1, -0.1, 0.04, 0.0])

    def u_of_t(t):
        return float(u_sw[np.searchsorted(t_sw, t, side="right") - 1])

    res = fa.simulate(plant, fa.OpenLoop(t_sw, u_sw, model), 0.3)
    assert res.success
    # the reference: the readable model with the three bristles and the friction work
    # as states; the motor's friction enters its torque, the output's the hub's, the
    # hysteresis the gear torque (linear spring, no transmission error)
    nd = model.n_modes + 2
    ns = 2 * nd
    fm, fj, fh = drive.friction_elements(P)
    N = P.gear_ratio

    def f(t, y):
        x, (zm, zj, zh, _) = y[:ns], y[ns:]
        vm, vj = x[nd], x[nd + 1]
        vd = vm / N - vj
        Fm, Fj, Fh = (float(fm.torque(zm, vm)), float(fj.torque(zj, vj)),
                      float(fh.torque(zh, vd)))
        dx = model.rhs(t, x, u_of_t(t) - Fm - Fh / N, Fh - Fj)
        return np.concatenate([dx, [float(fm.rate(zm, vm)), float(fj.rate(zj, vj)),
                                    float(fh.rate(zh, vd)), Fm * vm + Fj * vj + Fh * vd]])

    ys = []
    y0 = np.concatenate([model.rest_state(), np.zeros(4)])
    for a, b in zip(t_sw, np.append(t_sw[1:], 0.3), strict=True):   # the torque's pieces
        s = solve_ivp(f, (a, b), y0, method="Radau", rtol=1e-9, atol=1e-12,
                      dense_output=True)
        assert s.success
        ts = res.t[(res.t >= a) & (res.t < b)]
        ys.append(s.sol(ts).T)
        y0 = s.y[:, -1]
    ref = np.vstack(ys + [y0[None, :]])
    assert ref.shape[0] == res.t.size
    E = np.array([model.energy(y[:ns]) for y in ref])
    W = ref[:, ns + 3]
    E_in = E.max() + W.max()
    # the reference's own balance, after the last pulse (no input power)
    late = res.t >= 0.15
    assert np.ptp(E[late] + W[late]) <= 1e-7 * E_in
    hub = np.abs(res.y[:, 1] - ref[:, 1]).max() / np.ptp(ref[:, 1])
    rate = np.abs(res.y[:, nd] - ref[:, nd]).max() / np.ptp(ref[:, nd])
    assert hub <= 0.01 and rate <= 0.02
    i0 = np.searchsorted(res.t, 0.15)
    lost = model.energy(res.y[i0]) - model.energy(res.y[-1])
    assert lost == pytest.approx(W[-1] - W[i0], rel=0.01)


@pytest.mark.parametrize("changes, key", [
    ({"coulomb_friction": -0.01}, "drive.coulomb_friction"),
    ({"coulomb_friction": 0.02, "static_friction": 0.01}, "drive.static_friction"),
    ({"joint_coulomb_friction": 0.5, "joint_static_friction": 0.4},
     "drive.joint_static_friction"),
    ({"stribeck_velocity": 0.0}, "drive.stribeck_velocity"),
    ({"static_friction": 0.02}, "drive.coulomb_friction"),
    ({"hysteresis_loss": 61.0}, "drive.hysteresis_loss"),
    ({"bristle_stiffness": 0.0}, "drive.bristle_stiffness"),
    ({"viscous_friction": float("nan")}, "drive.viscous_friction"),
])
def test_bad_friction_settings_are_refused_in_one_line(changes, key):
    with pytest.raises(ConfigError) as err:
        Drive(**changes)
    msg = str(err.value)
    assert "\n" not in msg and key in msg


def test_the_size_17_preset_has_its_catalogue_friction_and_hysteresis():
    """The preset's starting torque is the breakaway, 2/3 of it the Coulomb level, and
    the hysteresis element's torque puts the loop's width at the manual's 1 arcmin."""
    d = Drive.size_17()
    assert d.static_friction == pytest.approx(0.034)
    assert d.coulomb_friction == pytest.approx(0.034 / 1.5)
    fm, _, fh = d.friction_elements(fa.TABLE_I)
    assert fm.stiffness == pytest.approx(34.0)             # 1 mrad of pre-sliding
    assert 2 * fh.static / d.K1 == pytest.approx(1.0 * ARCMIN)
    assert d.has_memory and not Drive().has_memory


def test_a_breakaway_ratio_follows_the_coulomb_level():
    """static_ratio keeps F_s / F_c as the Coulomb level changes (the preset's, so that a
    sweep over it from 0 is valid); both ways of giving it at once are refused."""
    assert Drive(coulomb_friction=0.02, static_ratio=1.5).static_friction == \
        pytest.approx(0.03)
    d = Drive.size_17(coulomb_friction=0.0)
    assert d.static_friction == 0.0 and not d.friction_elements(P)[0].has_bristle
    assert Drive.size_17(static_friction=0.05).static_friction == 0.05
    with pytest.raises(ConfigError, match="give one"):
        Drive(coulomb_friction=0.02, static_friction=0.03, static_ratio=1.5)
    with pytest.raises(ConfigError, match="drive.static_ratio"):
        Drive(coulomb_friction=0.02, static_ratio=0.5)
