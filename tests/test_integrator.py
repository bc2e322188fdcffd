"""Accuracy of the fixed-step RK4 between samples against a tight DOP853 reference.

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
  theta_J 4.6e-5, u_tip 3.6e-4.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flexarm import (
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


def _reference_loop(plant, controller, duration):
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
    x = plant.model.rest_state()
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


# open loop on the paper model and on the default (consistent stiffened) model
@pytest.fixture(scope="module", params=["paper", "stiffened"])
def open_loop_case(request):
    model = MODEL if request.param == "paper" else ArmModel(n_modes=2)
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
