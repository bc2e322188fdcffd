"""Model-based feedforward: the exact inverse of the nonlinear model, its zero-order-hold
table, periodic orbits and planned hub paths."""

import numpy as np
import pytest
import scipy.integrate
from scipy.interpolate import CubicSpline

import flexarm as fa
from flexarm.arm.drive import Drive
from flexarm.control import feedforward as ff
from flexarm.control import transition as tr

P = fa.TABLE_I
SINE = fa.Sine(2.0, 1.0)


@pytest.fixture(scope="module")
def model():
    return fa.ArmModel(P, 2)


@pytest.fixture(scope="module")
def sine_plan(model):
    orbit = ff.periodic_orbit(model, SINE)
    plan = tr.start_from_rest([model], SINE, orbits=[orbit])
    return orbit, plan, ff.inverse_dynamics(model, plan.path, 5.0, 1e-3)


def test_beam_integrator_against_dop853(model):
    """The compiled RK4 of the beam under the hub (omega_b h = 0.05) against DOP853 of the
    same beam rows from ArmModel (rtol 1e-11), over a period of the paper's sine: the tip
    deflection to 1e-10 of its peak, the beam's energy-weighted state (omega_i q_i, dq_i)
    to 1e-8 of its peak (measured 3e-11 and 5e-9: mode 2, at 198 rad/s, carries it)."""
    path = ff.SinePath(2.0, 1.0)
    beam = ff.HubDrivenBeam(model)
    run = beam.run(path, 0.0, 1.0, np.zeros(4))
    n, N = 2, P.gear_ratio

    def f(t, z):
        th = path.jet(t, 2)[:, 0]
        x = np.concatenate([[N * th[0], th[0]], z[:n], [N * th[1], th[1]], z[n:]])
        M = model.mass_matrix(x)
        rhs = -model.velocity_forces(x) - model.potential_forces(x)
        # the beam rows with the hub acceleration given
        ddq = np.linalg.solve(M[2:, 2:], rhs[2:] - M[2:, 1] * th[2])
        return np.concatenate([z[n:], ddq])

    sol = scipy.integrate.solve_ivp(f, (0, 1), np.zeros(4), method="DOP853", rtol=1e-11,
                                    atol=1e-13, t_eval=run.t[::50])
    dz = sol.y.T - run.z[::50]
    tip = model.modes.tip
    assert np.abs(dz[:, :n] @ tip).max() <= 1e-10 * np.abs(run.z[:, :n] @ tip).max()
    w = np.concatenate([model.modes.omega, np.ones(n)])
    assert np.linalg.norm(dz * w, axis=1).max() <= 1e-8 * np.linalg.norm(run.z * w,
                                                                            axis=1).max()


def test_continuous_feedforward_makes_the_hub_follow_the_path(model, sine_plan):
    """Open loop, the plant driven by the continuous inverse torque (a cubic spline through
    the planning grid, no hold) and integrated by DOP853 (rtol 1e-11) from the plan's own
    initial state follows the planned hub path across the junction at 1 s: within 3e-8
    rad (measured ~1e-8) and the beam within 3e-8 m of the planned tip deflection."""
    orbit, plan, tab = sine_plan
    spl = CubicSpline(tab.grid_t, tab.grid_tau)
    plant = fa.FlexiblePlant(model)
    path = plan.path
    # the torque was planned for the hold-compensated path; without a hold the plant
    # follows that one
    hold = ff.HoldCompensated(path, tab.sample_time)
    t_end = 1.2
    sol = scipy.integrate.solve_ivp(lambda t, x: plant.rhs(t, x, spl(t)), (0, t_end),
                                    model.rest_state(), method="DOP853", rtol=1e-11,
                                    atol=1e-13, dense_output=True)
    ts = np.linspace(0, t_end, 601)
    X = sol.sol(ts).T
    assert np.abs(X[:, 1] - hold.jet(ts, 0)[0]).max() < 3e-8
    run = ff.HubDrivenBeam(model).run(hold, 0.0, t_end, np.zeros(4), steps=12000)
    x_plan = np.zeros_like(X)
    x_plan[:, 2:4] = run.z[::20, :2]
    assert np.abs(model.tip_deflection(X) - model.tip_deflection(x_plan)).max() < 3e-8


def test_held_table_on_the_nominal_plant(model, sine_plan):
    """The 1 ms table (hold averages, hold-compensated) open loop through flexarm's loop:
    hub within 6e-5 deg of the sine over [1, 5] s (measured 3.7e-5 deg: the start's
    hold error leaves the beam a little off its orbit, and the undamped beam keeps that
    ring; 1.5e-5 with the modal start before the spline planner; a point sample
    leaves 0.36 deg), beam within 1e-6 of the reference state; peak 0.2126 N m on the
    default "elastica" model."""
    orbit, plan, tab = sine_plan
    res = fa.simulate(fa.FlexiblePlant(model), fa.OpenLoop(tab.t, tab.tau, model), 5.0)
    w = res.t >= 1.0
    err = np.degrees(np.abs(res.theta_J - SINE(res.t)[0])[w]).max()
    assert err < 6e-5
    k = np.arange(1000, 5000)
    assert np.abs(res.y[k, 2:4] - tab.x[k, 2:4]).max() < 1e-6
    assert tab.info["peak_torque_Nm"] == pytest.approx(0.2126, abs=1e-4)   # "stiffened": 0.2132
    assert tab.torque_tv(1.0, 5.0) < 1.0


def test_orbit_closes_and_the_start_lands_on_it(model, sine_plan):
    orbit, plan, tab = sine_plan
    run = ff.HubDrivenBeam(model).run(orbit.path, 0.0, orbit.period, orbit.z0)
    assert np.abs(run.z[-1] - orbit.z0).max() < 1e-10 * np.abs(orbit.z0).max()
    # undamped: the Floquet multipliers on the unit circle (to the integrator's 1e-4)
    assert np.allclose(np.abs(orbit.multipliers), 1.0, atol=1e-4)
    assert plan.residual_tip[0] < tr.PLAN_TOLERANCE
    # C^4 at the junction (t = 1 s), and the exact sine after it
    left, right = plan.path.pieces[1], plan.path.pieces[2]
    a, b = left.jet(1.0, 5)[:, 0], right.jet(1.0, 5)[:, 0]
    scale = np.abs(ff.SinePath(2.0, 1.0).jet(0.0, 5)[:, 0]).max(axis=0)
    tol = 2.0 * 1e-9 * (2 * np.pi)**np.arange(5)    # of the sine's derivatives' sizes
    assert np.all(np.abs(a[:5] - b[:5]) <= tol)
    assert abs(a[5] - b[5]) > 1e-3 * scale   # not vacuous: the 5th derivative jumps
    np.testing.assert_allclose(plan.path.jet(2.3, 4)[:, 0], ff.SinePath(2.0, 1.0).jet(2.3)[:, 0],
                               rtol=1e-14)
    # the reference state after the junction is on the orbit, but for the hold
    # compensation: the table's beam is that of the sine scaled by 1 + (w Ts)^2/12
    z_ref = np.concatenate([tab.x[2000, 2:4], tab.x[2000, 6:8]])
    assert np.abs(z_ref - orbit.z0).max() < 1e-5 * np.abs(orbit.z0).max()


def test_errors_name_the_setting(model):
    with pytest.raises(fa.ConfigError, match=r"reference = sine .* cannot be followed: .* "
                       r"above controller.torque_limit = 1.91 N m"):
        ff.inverse_dynamics(model, fa.Sine(2.0, 3.0), 0.5)
    with pytest.raises(fa.ConfigError, match="is not periodic: a periodic orbit needs a "
                       "periodic reference"):
        ff.periodic_orbit(model, fa.Quintic(0.0, 1.0, 0.0, 1.0))


def test_tip_vibration_metric_on_the_feedforward_run(model, sine_plan):
    """The nominal plant under the 1 ms table tracks the sine and its beam rides the
    periodic orbit: tip vibration (tip minus the orbit's forced deflection, t >= 1 s)
    about 1 um against 174.6 mm of forced deflection ("elastica"); the same run without the planned
    start (the rigid feedforward of the bare sine from rest) leaves millimetres."""
    from flexarm.sim.metrics import run_metrics

    orbit, plan, tab = sine_plan
    res = fa.simulate(fa.FlexiblePlant(model), fa.OpenLoop(tab.t, tab.tau, model), 5.0)
    m = run_metrics(res, 1.0, SINE, with_tip_vibration=True)
    assert m["forced_tip_mm"] == pytest.approx(174.6, abs=0.1)   # "stiffened": 175.6
    assert m["tip_vibration_mm"] < 0.005
    bare = ff.inverse_dynamics(model, SINE, 5.0, 1e-3, z0=np.zeros(4), torque_limit=None)
    x0 = model.rest_state()
    x0[model.layout.dtheta_J] = 4 * np.pi
    x0[model.layout.dtheta_M] = 400 * np.pi
    r2 = fa.simulate(fa.FlexiblePlant(model), fa.OpenLoop(bare.t, bare.tau, model), 5.0,
                     x0=x0)
    assert run_metrics(r2, 1.0, SINE, with_tip_vibration=True)["tip_vibration_mm"] > 1.0


@pytest.mark.parametrize("nl, peak", [("elastica", 0.2126), ("stiffened", 0.2132)])
def test_sine_table_peak_torque_on_each_accurate_link(nl, peak):
    """The paper's sine from rest (start_from_rest onto its orbit, 1 ms table): peak
    motor torque 0.2126 N m on "elastica" and 0.2132 N m on "stiffened" (measured; they
    differ by the stiffened model's 1.65 % geometric error at this amplitude,
    docs/fidelity.md), both far under the 1.91 N m limit."""
    m = fa.ArmModel(P, 2, nl)
    orbit = ff.periodic_orbit(m, SINE)
    plan = tr.start_from_rest([m], SINE, orbits=[orbit])
    tab = ff.inverse_dynamics(m, plan.path, 2.0, 1e-3)
    assert tab.info["peak_torque_Nm"] == pytest.approx(peak, abs=1e-4)


def test_the_feedforward_on_a_nominal_stiffness_curve(model, sine_plan):
    """The inverse twists the gear along the drive's curve (issue 22).
    - The planned motor angle puts the planned gear torque through the catalogue's
      three-segment spring at every sample (1e-9 of the peak: the curve's inverse and
      the spring agree to rounding).
    - The held table, open loop on the plant with that drive, follows the sine within
      2e-4 deg over [1, 5] s (measured 1.1e-4; the linear table on the linear plant,
      3e-5: the curve's kinks make the twist rate jump, which a held torque can only
      average).  Without the exact hold average of the twist's acceleration at the
      kinks, the open loop drifted 0.012 deg/s.
    - The linear table on that plant errs by the motor's inertia torque for the twist
      rate it gets wrong: over 20 times more (measured 0.019 deg).  Closed loop it also
      sets the motor's reference off by the twist it gets wrong, 1.3e-3 rad at the
      sine's torque peak."""
    orbit, plan, lin = sine_plan
    drive = Drive.size_17(lost_motion=0.0, transmission_error=0.0, coulomb_friction=0.0,
                          hysteresis_loss=0.0)
    tab = ff.inverse_dynamics(model, plan.path, 5.0, 1e-3, drive=drive)
    assert tab.info["stiffness_curve"] == "three_segment"
    N, K = P.gear_ratio, P.gear_stiffness
    twist = tab.x[:, 0] / N - tab.x[:, 1]
    # the planned gear torque at the samples: the linear plan's, K times its twist
    F = K * (lin.x[:, 0] / N - lin.x[:, 1])
    assert np.abs(drive.torque(twist, K) - F).max() <= 1e-9 * np.abs(F).max()
    plant = fa.FlexiblePlant(model, drive)
    res = fa.simulate(plant, fa.OpenLoop(tab.t, tab.tau, model), 5.0)
    w = res.t >= 1.0
    err = np.degrees(np.abs(res.theta_J - SINE(res.t)[0])[w]).max()
    assert err < 2e-4
    res_lin = fa.simulate(plant, fa.OpenLoop(lin.t, lin.tau, model), 5.0)
    assert np.degrees(np.abs(res_lin.theta_J - SINE(res_lin.t)[0])[w]).max() > 20 * err
