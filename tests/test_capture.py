"""A payload caught or released during a run (flexarm.arm.capture, issue 23): the model
after the change in the run's coordinates against the payload's own modes, the contact
law against an independent impulse balance at the tip, energy across a capture on the
undamped plant, the compiled and the Python loops through an event, and the scenario's
[[events]] table."""

from pathlib import Path

import numpy as np
import pytest

import flexarm as fa
from flexarm.arm.capture import PayloadChange, after_change, payload_change
from flexarm.errors import ConfigError
from flexarm.io.tomlfile import load_toml
from flexarm.scenario import build, resolve

P = fa.TABLE_I
SCEN = Path(fa.__file__).resolve().parents[2] / "scenarios"


@pytest.fixture(scope="module")
def model():
    return fa.ArmModel(P, 2)


def _state(model, seed=0):
    """A moving, deflected state: 3 rad/s at the hub, tens of mm at the tip."""
    rng = np.random.default_rng(seed)
    x = model.rest_state(0.3)
    x[2:4] = [0.02, -0.004]
    x[4:] = [300.0, 3.0, *rng.normal(scale=[0.5, 0.2])]
    x[0] = P.gear_ratio * 0.3 + 1e-4
    return x


@pytest.mark.parametrize("m", [0.15, 0.25, 0.4])
def test_the_run_keeps_its_basis_and_it_gives_the_new_payloads_frequencies(model, m):
    """The 0.2 kg shapes with another payload: modal mass I + dm phi(L) phi(L)^T, bending
    stiffness still diag(omega^2); the first two chain frequencies (free and motor
    locked) those of the payload's own modes within 1e-5 and 1e-4 (two n = 2 Ritz bases
    of one arm: measured <= 2e-6 and 7.5e-5 at 0.4 kg); the compiled right-hand side the
    readable one (1e-11 of its largest entry, as tests/test_elastica.py)."""
    after = after_change(model, m)
    own = fa.ArmModel(P.replace(tip_mass=m), 2)
    tip = model.modes.tip
    assert np.allclose(after.modes.modal_mass, np.eye(2) + (m - 0.2) * np.outer(tip, tip),
                       atol=1e-12)
    assert np.array_equal(after.omega2, model.omega2)
    for locked in (False, True):
        a, b = after.chain_frequencies(locked), own.chain_frequencies(locked)
        assert a[0] == pytest.approx(b[0], rel=1e-5)
        assert a[1] == pytest.approx(b[1], rel=1e-4)
    x = _state(after)
    out = fa.FlexiblePlant(after).rhs(0.0, x, 0.1)
    ref = after.rhs(0.0, x, 0.1)
    assert np.abs(out - ref).max() <= 1e-11 * np.abs(ref).max()


def _tip_jacobians(model, x, h=1e-7):
    """d(tip position)/dg and d(tip tangent angle)/dg by central differences, g = (theta_M,
    theta_J, q): the tip's inertial velocity is J_p dg/dt, its rate of turn J_r dg/dt."""
    nd = model.n_modes + 2
    Jp = np.empty((2, nd))
    Jr = np.empty(nd)
    for i in range(nd):
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        Jp[:, i] = (model.tip_position(xp) - model.tip_position(xm)) / (2 * h)
        Jr[i] = ((xp[1] + model.tip_slope(xp)) - (xm[1] + model.tip_slope(xm))) / (2 * h)
    return Jp, Jr


def test_a_capture_is_the_impulse_balance_at_the_tip(model):
    """A capture of 0.1 kg and 2e-4 kg m^2 against Newton's law of impact, computed apart
    from the mass matrices: the object leaves at the tip's velocity and rate of turn after,
    v+ = J_p g'+ and w+ = J_r g'+, so it took the impulse P = dm v+ and the angular
    impulse H = dJ w+; the arm took -P and -H at the tip: M_before (g'+ - g'-) =
    -(J_p^T P + J_r H), to 1e-7 of the momentum (the Jacobians' differences).  The motor's
    rate is unchanged (no impulse passes a spring), the link's angular momentum passes
    whole to link and object, and kinetic energy is lost."""
    x = _state(model)
    after, y, info = payload_change(model, x, 0.3, 2e-4)
    assert info["kind"] == "capture"
    nd = model.n_modes + 2
    v0, v1 = x[nd:], y[nd:]
    assert np.array_equal(y[:nd], x[:nd])
    Jp, Jr = _tip_jacobians(model, x)
    P_obj = 0.1 * (Jp @ v1)
    H_obj = 2e-4 * (Jr @ v1)
    M0 = model.mass_matrix(x)
    lhs = M0 @ (v1 - v0)
    rhs = -(Jp.T @ P_obj + Jr * H_obj)
    assert np.abs(lhs - rhs).max() <= 1e-7 * np.abs(M0 @ v0).max()
    assert v1[0] == pytest.approx(v0[0], rel=1e-12)
    L0, L1 = info["angular_momentum_Nms"]
    assert L1 == pytest.approx(L0, rel=1e-12)
    T0, T1 = info["kinetic_energy_J"]
    assert 0 < T0 - T1 < T0


def test_a_release_keeps_the_velocities_and_the_object_takes_its_energy(model):
    """A release of 0.1 kg: velocities continuous, and the arm's kinetic energy after
    (on the lighter model) is the energy before less the object's, 1/2 dm |v_tip|^2 (to
    1e-7: the tip Jacobian's differences)."""
    x = _state(model, 1)
    after, y, info = payload_change(model, x, 0.1)
    assert info["kind"] == "release" and np.array_equal(y, x)
    Jp, _ = _tip_jacobians(model, x)
    v_tip = Jp @ x[model.n_modes + 2:]
    T0, T1 = info["kinetic_energy_J"]
    assert T1 == pytest.approx(T0 - 0.5 * 0.1 * v_tip @ v_tip, rel=1e-7)


def test_energy_is_conserved_on_either_side_of_a_capture():
    """The undamped plant (no modal damping, ideal drive, no torque, no disturbance)
    spun up and left free, a capture at 0.5 s: T + V constant to 1e-6 before (the model
    of 0.2 kg) and after (the model of 0.25 kg; ETD4's error at 3 substeps per ms on this
    swing, measured 2e-7), and the jump between them the impact's loss in the event's
    record."""
    p = P.replace(modal_damping=0.0)
    m = fa.ArmModel(p, 2)
    x0 = m.rest_state()
    x0[m.layout.dtheta_J] = 2.0
    x0[m.layout.dtheta_M] = 2.0 * p.gear_ratio
    x0[m.layout.q] = [0.01, -0.001]
    ctrl = fa.OpenLoop([0.0], [0.0], m, 1e-3)
    res = fa.simulate(fa.FlexiblePlant(m), ctrl, 1.0, x0=x0,
                      events=[PayloadChange(0.5, 0.25)])
    assert res.status == 0
    (ev,) = res.info["events"]
    after = after_change(m, 0.25)
    before = res.t < 0.5
    E0 = np.array([m.energy(x) for x in res.y[before]])
    E1 = np.array([after.energy(x) for x in res.y[~before]])
    assert np.ptp(E0) <= 1e-6 * E0[0] and np.ptp(E1) <= 1e-6 * E1[0]
    T0, T1 = ev["kinetic_energy_J"]
    assert E0[-1] - E1[0] == pytest.approx(T0 - T1, rel=1e-6)


def test_the_compiled_and_the_python_loop_agree_through_an_event():
    """rig_sine's controller through a capture at 0.6 s, in the compiled loop and in the
    Python loop (its step(t, z)): the same run, bit for bit."""
    raw = load_toml(SCEN / "rig_sine.toml")
    raw["simulation"]["duration"] = 1.0
    s = build(resolve(raw, SCEN))
    ev = [PayloadChange(0.6, 0.25)]
    a = fa.simulate(s.plant, s.controller, 1.0, s.disturbance, sensor=s.sensor, events=ev)
    b = fa.simulate(s.plant, s.controller, 1.0, s.disturbance, sensor=s.sensor, events=ev,
                    force_python=True)
    assert a.status == b.status == 0
    assert np.array_equal(a.y, b.y) and np.array_equal(a.tau, b.tau)
    assert a.info["events"] == b.info["events"]


def test_a_scenarios_events_table():
    """[[events]]: resolved in time order and written back; the run records each event in
    its metrics; bad entries are refused in one line naming the setting."""
    raw = load_toml(SCEN / "rig_capture.toml")
    st = resolve(raw, SCEN)
    assert st["events"] == [{"time": 2.5, "tip_mass": 0.25}]
    for bad, key in (([{"time": 9.0, "tip_mass": 0.25}], "events.time"),
                     ([{"time": 1.0}], "events.tip_mass"),
                     ([{"time": 1.0, "tip_mass": -0.1}], "events.tip_mass"),
                     ([{"time": 1.0, "tip_mass": 0.25, "mass": 1}], "events.mass"),
                     ([{"time": 1.0, "tip_mass": 1e4}], "arm.tip_mass"),
                     ("capture", "events")):
        r = load_toml(SCEN / "rig_capture.toml")
        r["events"] = bad
        with pytest.raises(ConfigError) as err:
            resolve(r, SCEN)
        assert "\n" not in str(err.value) and key in str(err.value)
    r = load_toml(SCEN / "rig_capture.toml")
    r["model"]["nonlinearity"] = "linear"
    with pytest.raises(ConfigError, match="model.nonlinearity = 'elastica'"):
        resolve(r, SCEN)
    with pytest.raises(ConfigError, match="opposite directions"):
        after_change(fa.ArmModel(P.replace(tip_inertia=1e-3), 2), 0.3, 0.0)
