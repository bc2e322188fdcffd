"""Accuracy of the integrators between samples, RK4 and ETD4, against a tight DOP853
reference.

The reference runs the same sampled-data loop in Python: at each sample it calls the
controller on its own state, holds the torque, and integrates the plant's right-hand
side across the sample with ``solve_ivp(method="DOP853", rtol=1e-10, atol=1e-12)``.
Errors are the max over the run of |theta_J - theta_J,ref| and |u_tip - u_tip,ref|,
each divided by the peak of the reference signal.

Measured (Table I, two modes, gear mode 5234 rad/s):

* open-loop torque profile, Ts = 1 ms, 1 s, RK4 with omega_h = 0.25 (21 substeps):
  theta_J 4.5e-9, u_tip 4.2e-8 of peak; omega_h = 0.125: 2.8e-10, 2.6e-9 (4th order);
* composite FuzzySMC.design + FastFeedback.lqr, Ts = 0.2 ms (the continuous LQR fast
  gain destabilises a 1 ms loop), 0.5 s, omega_h = 0.25 (5 substeps): theta_J 3.3e-6,
  u_tip 2.5e-5 of peak; omega_h = 0.125: 9.1e-9, 1.3e-7.  The closed loop is much more
  sensitive than the open loop: the high-gain fast feedback re-injects the RK4 phase
  error of the gear mode every sample and the sgn term amplifies small differences.
* the default omega_h = 0.5 (11 substeps per ms): open loop theta_J 4.2e-8 / 3.6e-8,
  u_tip 3.9e-7 / 3.4e-7 of peak (paper / stiffened); the stiff composite at 0.2 ms
  theta_J 4.6e-5, u_tip 3.6e-4.  These smooth 1 s cases flatter RK4: where a torque step
  rings the undamped gear mode for long, its phase error adds up (3.7e-5 of peak tip
  deflection on the 2 s "bang-bang small" of docs/fidelity.md, n = 2), and at n = 6 the
  paper-amplitude case has 1.4e-5 (flexarm.sim.integrator).

ETD4 (issue 13; "elastica", the default, and "linear"): the linear part, gear spring
included, on the mass matrix frozen at each sample, integrated exactly, at 3 substeps per
ms for n = 2..4.  Measured on "elastica", n = 2: the paper-amplitude open loop
6.2e-10 / 1.1e-9 of peak over 0.6 s, the re-tuned composite 1.7e-9 / 8.2e-9 over 0.5 s;
on "linear" it is the exact ZOH flow.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flexarm import (
    ETD4,
    RK4,
    ArmModel,
    Composite,
    FastFeedback,
    FlexiblePlant,
    FuzzySMC,
    OpenLoop,
    Recorder,
    Sine,
    simulate,
)
from flexarm.arm import kernel as pk

# the measured numbers above are for the paper's model; the composite loop chatters (sgn)
# and its sensitivity to the integration error depends on the trajectory
MODEL = ArmModel(n_modes=2, nonlinearity="paper")
PLANT = FlexiblePlant(MODEL)


def _reference_loop(plant, controller, duration, x0=None):
    """States at the samples from the sampled-data loop integrated by DOP853."""
    arrays = plant.arrays()
    dp = np.zeros(5)  # no disturbance
    ns = plant.state_size

    def f(t, x, tau):
        out = np.empty(ns)
        pk.rhs(t, x, tau, *arrays, dp, 0, out)
        return out

    # the kernel right-hand side used here is the model's (readable) one
    x_test = np.linspace(-0.3, 0.4, ns) * np.array([100, 1, 0.01, 0.001, 100, 1, 0.1, 0.01])
    np.testing.assert_allclose(f(0.0, x_test, 0.02), plant.model.rhs(0.0, x_test, 0.02),
                               rtol=1e-12, atol=1e-9)
    Ts = controller.sample_time
    n = round(duration / Ts)
    x = plant.model.rest_state() if x0 is None else np.array(x0, float)
    controller.reset()
    states, torques = [x.copy()], []
    for k in range(n):
        t = k * Ts
        tau = float(controller.step(t, x.copy()))
        torques.append(tau)
        sol = solve_ivp(f, (t, t + Ts), x, method="DOP853", rtol=1e-10, atol=1e-12,
                        args=(tau,))
        assert sol.success
        x = sol.y[:, -1]
        states.append(x.copy())
    return np.array(states), np.array(torques)


def _errors(res, X):
    th_ref = X[:, 1]
    u_ref = MODEL.tip_deflection(X)
    e_th = np.abs(res.y[:, 1] - th_ref).max() / np.abs(th_ref).max()
    e_u = np.abs(res.u_tip - u_ref).max() / np.abs(u_ref).max()
    return e_th, e_u


# open loop on the paper model and on the consistent stiffened model (RK4's default kinds)
@pytest.fixture(scope="module", params=["paper", "stiffened"])
def open_loop_case(request):
    model = MODEL if request.param == "paper" else ArmModel(n_modes=2,
                                                             nonlinearity="stiffened")
    plant = FlexiblePlant(model)
    Ts = 1e-3
    t = np.arange(0.0, 1.0, Ts)
    tau = 0.02 * np.sin(2 * np.pi * 2.0 * t) * (t < 0.5)  # then free vibration
    ctrl = OpenLoop(t, tau, model, sample_time=Ts)
    X, torques = _reference_loop(plant, ctrl, 1.0)
    return ctrl, X, torques, plant


@pytest.fixture(scope="module")
def composite_case():
    Ts = 2e-4
    slow = FuzzySMC.design(MODEL, Sine(amplitude=0.3, frequency=0.5), lam=5.0, sample_time=Ts)
    ctrl = Composite(slow, FastFeedback.lqr(MODEL))
    X, torques = _reference_loop(PLANT, ctrl, 0.5)
    return ctrl, X, torques


def _run(ctrl, duration, omega_h, plant=PLANT):
    res = simulate(plant, ctrl, duration, integrator=RK4(omega_h=omega_h),
                   recorder=Recorder(1.0 / ctrl.sample_time))
    assert res.success, res.message
    return res


def test_open_loop_rk4_against_dop853(open_loop_case):
    """Open loop: the default step is accurate to 1e-7 of peak (measured 4.2e-8 on the
    paper model), on the paper and on the default stiffened model."""
    ctrl, X, torques, plant = open_loop_case
    res = _run(ctrl, 1.0, 0.25, plant)
    assert res.substeps == 21
    np.testing.assert_array_equal(res.tau[:-1], torques)
    assert np.abs(X[:, 1]).max() > 0.3 and np.abs(MODEL.tip_deflection(X)).max() > 0.02
    e_th, e_u = _errors(res, X)
    assert e_th < 1e-7
    assert e_u < 1e-7
    # halving the step: fourth-order convergence (measured ratio 16.3), so the error is
    # RK4's and not the reference's
    e_th2, e_u2 = _errors(_run(ctrl, 1.0, 0.125, plant), X)
    assert e_th / e_th2 > 10 and e_u / e_u2 > 10


def test_composite_rk4_against_dop853(composite_case):
    """Closed loop with the fast LQR: 1e-4 of peak at the default step (measured
    theta_J 3.3e-6, u_tip 2.5e-5), 1e-6 at omega_h = 0.125 (measured 1.3e-7)."""
    ctrl, X, torques = composite_case
    res = _run(ctrl, 0.5, 0.25)
    assert np.abs(MODEL.tip_deflection(X)).max() > 0.01
    e_th, e_u = _errors(res, X)
    assert e_th < 1e-4
    assert e_u < 1e-4
    res2 = _run(ctrl, 0.5, 0.125)
    e_th2, e_u2 = _errors(res2, X)
    assert e_th2 < 1e-6
    assert e_u2 < 1e-6
    assert e_u / e_u2 > 10
    # torques follow the reference loop's closely
    assert np.abs(res2.tau[:-1] - torques).max() < 1e-5 * np.abs(torques).max()


def test_default_step_open_loop(open_loop_case):
    """The default omega_h = 0.5 (11 substeps at n = 2): 1e-6 of peak in open loop,
    three orders below the model's own error against the exact beam (docs/fidelity.md)."""
    ctrl, X, torques, plant = open_loop_case
    res = simulate(plant, ctrl, 1.0, recorder=Recorder(1.0 / ctrl.sample_time))
    assert res.success and res.substeps == 11
    e_th, e_u = _errors(res, X)
    assert e_th < 1e-6
    assert e_u < 1e-6


def test_default_step_stiff_closed_loop(composite_case):
    """With the stiff continuous-time fast gain at 0.2 ms the default step is 16x the
    0.25 error: within 1e-3 of peak, the model's fidelity level; use omega_h = 0.25 or
    less for such loops when more is needed."""
    ctrl, X, torques = composite_case
    res = simulate(PLANT, ctrl, 0.5, recorder=Recorder(1.0 / ctrl.sample_time))
    assert res.success
    e_th, e_u = _errors(res, X)
    assert e_th < 1e-3
    assert e_u < 1e-3


# --- ETD4: the exponential integrator (issue 13) --------------------------------------------
ELASTICA = ArmModel(n_modes=2, nonlinearity="elastica")


@pytest.fixture(scope="module")
def paper_amplitude_case():
    """Issue 13's open loop on "elastica", n = 2: the hub from rest onto 2 sin(2 pi t)
    (geometric_beam.paper_amplitude_case), the first 0.6 s (peak tip deflection 0.1 m at
    8 rad/s by then), against the DOP853 loop."""
    from geometric_beam import paper_amplitude_case

    case = paper_amplitude_case(ELASTICA.params, duration=0.6)
    ctrl = OpenLoop(np.maximum(case.times[:-1] - 0.25 * case.sample, 0.0), case.held,
                    ELASTICA, sample_time=case.sample)
    plant = FlexiblePlant(ELASTICA)
    X, torques = _reference_loop(plant, ctrl, case.duration)
    return ctrl, X, torques, plant


def _run_etd(ctrl, duration, plant, **kw):
    res = simulate(plant, ctrl, duration, integrator=ETD4(**kw),
                   recorder=Recorder(1.0 / ctrl.sample_time))
    assert res.success, res.message
    return res


def _errors_of(model, res, X):
    th_ref, u_ref = X[:, 1], model.tip_deflection(X)
    return (np.abs(res.y[:, 1] - th_ref).max() / np.abs(th_ref).max(),
            np.abs(model.tip_deflection(res.y) - u_ref).max() / np.abs(u_ref).max())


def test_etd4_against_dop853_paper_amplitude(paper_amplitude_case):
    """ETD4 at its default rule (3 substeps per 1 ms at n = 2, where RK4 takes 11) on
    the paper-amplitude open loop: within 1e-7 of peak on theta_J and u_tip (measured
    6.2e-10 / 1.1e-9), far below the model's own error against the exact beam (1e-4,
    docs/fidelity.md).  Twice the substeps cut the error by 13 (measured; fourth order:
    16), so it is ETD4's and not the reference's."""
    ctrl, X, torques, plant = paper_amplitude_case
    res = _run_etd(ctrl, 0.6, plant)
    assert res.substeps == 3
    np.testing.assert_array_equal(res.tau[:-1], torques)
    assert np.abs(ELASTICA.tip_deflection(X)).max() > 0.05
    e_th, e_u = _errors_of(ELASTICA, res, X)
    e_th2, e_u2 = _errors_of(ELASTICA, _run_etd(ctrl, 0.6, plant, min_substeps=6), X)
    assert e_th < 1e-6 and e_u < 1e-6, (e_th, e_u)
    assert e_th / e_th2 > 8 and e_u / e_u2 > 8, (e_th / e_th2, e_u / e_u2)


@pytest.fixture(scope="module")
def elastica_composite_case():
    """The re-tuned composite of flexarm reproduce (design_flexible: fuzzy SMC + discrete
    LQR, Ts = 1 ms) on "elastica", n = 2, started on the reference 2 sin(2 pi t), 0.5 s."""
    from flexarm import design_flexible

    d = design_flexible(ELASTICA, 1e-3)
    ctrl = d.composite(ELASTICA, Sine(2.0, 1.0))
    x0 = ELASTICA.rest_state()
    x0[ELASTICA.layout.dtheta_J] = 4 * np.pi
    x0[ELASTICA.layout.dtheta_M] = ELASTICA.params.gear_ratio * 4 * np.pi
    plant = FlexiblePlant(ELASTICA)
    X, torques = _reference_loop(plant, ctrl, 0.5, x0)
    return ctrl, X, torques, plant, x0


def test_etd4_against_dop853_closed_loop(elastica_composite_case):
    """ETD4 at its default rule in the re-tuned closed loop on "elastica": within 1e-6 of
    peak (measured 1.7e-9 / 8.2e-9 on theta_J / u_tip over 0.5 s); the torques follow the
    reference loop's to 1e-4 of their peak (measured 1e-5; the fuzzy law's sgn(s) makes
    them the most sensitive signal)."""
    ctrl, X, torques, plant, x0 = elastica_composite_case
    res = simulate(plant, ctrl, 0.5, x0=x0, recorder=Recorder(1.0 / ctrl.sample_time))
    assert res.success and res.substeps == 3, res.message
    e_th, e_u = _errors_of(ELASTICA, res, X)
    assert e_th < 1e-6 and e_u < 1e-6, (e_th, e_u)
    assert np.abs(res.tau[:-1] - torques).max() < 1e-4 * np.abs(torques).max()


def test_etd4_is_the_exact_flow_of_the_linear_model():
    """On "linear" the remainder N is the held torque alone, so ETDRK4 is the exact
    zero-order-hold flow whatever the step: one substep per 1 ms sample equals the ZOH
    state-space discretisation e^{A Ts} x + B_d tau to 1e-11, although the gear mode
    (5,234 rad/s) turns by 5 rad in the step, where RK4 is unstable beyond 2.8."""
    import scipy.linalg

    lin = ArmModel(n_modes=2, nonlinearity="linear")
    A, B = lin.linearize()
    Ts = 1e-3
    Z = np.zeros((A.shape[0] + 1,) * 2)
    Z[:-1, :-1], Z[:-1, -1] = A * Ts, B[:, 0] * Ts
    F = scipy.linalg.expm(Z)
    Ad, Bd = F[:-1, :-1], F[:-1, -1]
    x = lin.rest_state()
    x[2], x[6], x[5] = 1e-3, 0.5, 0.2
    ctrl = OpenLoop([0.0], [0.3], lin, sample_time=Ts)
    res = simulate(FlexiblePlant(lin), ctrl, Ts, x0=x, integrator=ETD4(min_substeps=1,
                                                                        omega_h=2.0),
                   recorder=Recorder(1.0 / Ts))
    assert res.substeps == 1
    np.testing.assert_allclose(res.y[-1], Ad @ x + Bd * 0.3, rtol=1e-11,
                               atol=1e-11 * np.abs(Ad @ x).max())


def test_etd4_substep_rule():
    """max(3, ceil(Ts omega_b / 0.5)), omega_b the fastest clamped-beam mode: 3, 3, 3, 5,
    7 substeps per 1 ms for n = 2..6 (RK4: 11, 19, 22, 24, 27, set by the gear mode)."""
    got = {n: ETD4().substeps(FlexiblePlant(ArmModel(n_modes=n, nonlinearity="elastica")),
                              1e-3) for n in range(2, 7)}
    assert got == {2: 3, 3: 3, 4: 3, 5: 5, 6: 7}
    rk4 = {n: RK4().substeps(FlexiblePlant(ArmModel(n_modes=n, nonlinearity="elastica")),
                             1e-3) for n in range(2, 7)}
    assert all(rk4[n] > 3 * got[n] for n in (2, 3, 4))


def test_default_integrator_and_refusals():
    """ETD4 is the default for the flexible "elastica" and "linear" plants, RK4 for the
    others and for the rigid plant (whose results stay those of before issue 13).  ETD4
    is refused, in one line that says why, for the rigid plant only: it has no stiff
    linear part."""
    from flexarm import ConfigError, RigidPlant
    from flexarm.sim import default_integrator

    for nl, kind in (("elastica", ETD4), ("linear", ETD4), ("stiffened", RK4),
                     ("paper", RK4), ("stiffened_second_order", RK4)):
        model = ArmModel(n_modes=2, nonlinearity=nl)
        assert isinstance(default_integrator(FlexiblePlant(model)), kind), nl
        assert isinstance(default_integrator(RigidPlant(model)), RK4)
    ctrl = OpenLoop([0.0], [0.0], ELASTICA, sample_time=1e-3)
    with pytest.raises(ConfigError) as err:
        simulate(RigidPlant(ELASTICA), ctrl, 0.01, integrator=ETD4())
    msg = str(err.value)
    assert "\n" not in msg and 'integrator = "etd4"' in msg and '"rk4"' in msg
    assert "no stiff linear part" in msg


def test_etd4_on_the_other_models(open_loop_case):
    """ETD4 also integrates "paper", whose gear mode slides from 5,234 to about 500 rad/s
    as I_0 + q^T M_u q grows with the deflection (A frozen at each sample follows it; at
    rest it diverged, the prototype's finding), and "stiffened".  On the open-loop
    profile, 3 substeps against DOP853: within 1e-6 of peak (measured 1.3e-9 for "paper",
    1.2e-10 for "stiffened"; at the paper's amplitude "paper" has 1.6e-8)."""
    ctrl, X, torques, plant = open_loop_case
    res = _run_etd(ctrl, 1.0, plant)
    e_th, e_u = _errors(res, X)
    assert e_th < 1e-6 and e_u < 1e-6, (e_th, e_u)


@pytest.mark.parametrize("nl", ["elastica", "stiffened", "linear"])
def test_etd4_frozen_matrices_are_the_exponentials(nl):
    """The kernel's ETDRK4 matrices (the power series of flexarm.arm.kernel.etd_freeze,
    from the factor of M(q) its RHS leaves behind) equal scipy's augmented-matrix
    exponentials (flexarm.sim.integrator.etd_matrices) of A = [[0, I], [-M(q)^-1 K, 0]]
    at a deflected, moving state, payload inertia and damping on, for 3, 7 and 1 substeps
    per 1 ms (omega_max h up to 10 at n = 4): A, e^{Ah} and e^{Ah/2} whole, and the
    velocity columns of the four others (those that meet N, whose top half is zero), each
    to 1e-10 of its largest entry (measured <= 2e-11)."""
    from flexarm.sim.integrator import etd_matrices, frozen_matrix

    params = MODEL.params.replace(modal_damping=0.01, joint_damping=0.05, tip_inertia=2e-4)
    for n in (2, 4):
        model = ArmModel(params, n, nl)
        arrays = FlexiblePlant(model).arrays()
        x = model.rest_state()
        x[2], x[n + 3] = 0.2 / model.modes.tip[0], 3.0
        ns = x.size
        for h in (1e-3 / 3, 1e-3 / 7, 1e-3):
            etd = np.zeros((7, ns, ns))
            pk.steps(0.0, x.copy(), 0.0, h, 1, False, ETD4.method, *arrays, np.zeros(5), 0,
                     etd, np.empty((pk.WORK_ROWS, ns)), np.empty((4, ns // 2)))
            ref = etd_matrices(frozen_matrix(model, x), h)
            for e in range(7):
                cols = slice(None) if e < 3 else slice(ns // 2, None)
                err = np.abs(etd[e][:, cols] - ref[e][:, cols]).max()
                assert err <= 1e-10 * np.abs(ref[e][:, cols]).max(), (n, h, e)


def test_etd4_holds_the_energy_of_a_released_beam():
    """Undamped "elastica", n = 2, released at rest from 20 cm of tip deflection with the
    gear relaxed, so that the gear mode rings (about 1 % of the energy) while the beam
    swings through 29 % of L: over 10 s ETD4 (3 substeps) holds T + V to 1e-3 (measured
    9.5e-5; RK4 loses the ringing gear mode's 7e-3 and then holds).  With the linear part
    frozen at rest instead of at each sample, ETD4 gained 83 % here: the inertia's change
    with the shape multiplied the gear spring's force in the explicit remainder
    (flexarm.sim.integrator)."""
    x0 = ELASTICA.rest_state()
    x0[2] = 0.2 / ELASTICA.modes.tip[0]
    ctrl = OpenLoop([0.0], [0.0], ELASTICA)
    res = simulate(FlexiblePlant(ELASTICA), ctrl, 10.0, x0=x0, recorder=Recorder(100))
    assert res.success and res.substeps == 3
    E = np.array([ELASTICA.energy(y) for y in res.y])
    assert np.abs(E / E[0] - 1.0).max() < 1e-3


@pytest.mark.parametrize("force_python", [False, True])
def test_etd4_freezes_once_per_sample_whatever_the_record_rate(force_python):
    """A record rate above the sample rate splits each sample into several stepper calls;
    ETD4's linear part stays the one frozen at the sample's start, so the states at the
    samples are those of a 1 kHz record, to the bit (it was re-frozen at every record
    instant, and the trajectory then depended on the recorder)."""
    import flexarm as fa

    model = fa.ArmModel(n_modes=2)
    plant = fa.FlexiblePlant(model)
    law = fa.design_flexible(model, 1e-3).composite(model, fa.Sine(2.0, 1.0))
    x0 = model.rest_state()
    x0[model.layout.dtheta_J] = 4 * np.pi
    x0[model.layout.dtheta_M] = 400 * np.pi
    runs = [fa.simulate(plant, law, 0.05, x0=x0, integrator=ETD4(), recorder=fa.Recorder(r),
                        force_python=force_python) for r in (1000.0, 3000.0)]
    np.testing.assert_array_equal(runs[1].y[::3], runs[0].y)
