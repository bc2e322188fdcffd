"""LinearController: any discrete LTI controller in the compiled loop, and sample by sample
from plain Python, on the rig's sensors."""

import control
import numpy as np
import pytest

import flexarm as fa
from flexarm.arm import SensorSet
from flexarm.control.lti import Feedforward, LinearController

P = fa.TABLE_I
TS = 1e-3


def _lqg(model, sensors):
    """A textbook LQG on the ZOH model (observer form, the estimator told the commanded
    torque): x^_{k|k} = x^ + M (z - H x^), tau = -K x^_{k|k}, x^+ = Phi x^_{k|k} + Gam tau."""
    sysd = model.statespace(sample_time=TS)
    Phi, Gam = np.asarray(sysd.A), np.asarray(sysd.B)
    H, _ = sensors.linearize(model)
    ns = Phi.shape[0]
    Q = np.diag([0.0, 1e4] + [1e2] * model.n_modes + [0.0, 1.0] + [1.0] * model.n_modes)
    K, _, _ = control.dlqr(Phi, Gam, Q, np.array([[1e2]]))
    W = np.diag([1e-6] * ns)
    _, P_, _ = control.dlqe(Phi, np.eye(ns), H, W, sensors.covariance())
    M = P_ @ H.T @ np.linalg.inv(H @ P_ @ H.T + sensors.covariance())
    IMH = np.eye(ns) - M @ H
    Ac, Bc, Bw = Phi @ IMH, Phi @ M, Gam[:, 0]
    Cc, Dc = -K @ IMH, -K @ M
    return Ac, Bc, Bw, Cc, Dc


@pytest.fixture(scope="module")
def rig():
    model = fa.ArmModel(P, 2)
    sensors = SensorSet.rig(seed=3)
    Ac, Bc, Bw, Cc, Dc = _lqg(model, sensors)
    ctrl = LinearController(model, Ac, Bc, Cc, Dc, TS, sensors, Bw=Bw, torque_limit=1.91)
    x0 = model.rest_state(0.02)            # the estimator starts at rest at 0: wrong
    res = fa.simulate(fa.FlexiblePlant(model), ctrl, 3.0, x0=x0)
    return model, sensors, ctrl, res, (Ac, Bc, Bw, Cc, Dc)


def test_lqg_on_the_rig_sensors_regulates_the_nonlinear_plant(rig):
    model, sensors, ctrl, res, _ = rig
    assert res.success, res.message
    assert res.z_labels == sensors.labels()
    assert abs(res.theta_J[0]) == pytest.approx(0.02)
    # a plain textbook design (slow: its estimator leaves the first mode at zeta 0.05),
    # not a tuned one: it pulls the 0.02 rad offset in and the beam's vibration decays
    late, early = res.t > 2.5, (res.t > 0.2) & (res.t < 0.7)
    assert np.abs(res.theta_J[late]).max() < 0.05 * 0.02
    assert np.abs(res.u_tip[late]).max() < 0.5 * np.abs(res.u_tip[early]).max()
    assert np.abs(res.tau).max() <= 1.91 + 1e-12


def test_step_from_plain_python_gives_the_compiled_torques(rig):
    """Replaying the recorded measurements through step() sample by sample gives every
    torque of the compiled loop, bit for bit."""
    model, sensors, ctrl, res, _ = rig
    ctrl.reset()
    per_sample = res.tau[:-1].reshape(-1, 1)[:, 0]       # Recorder(1000): one per sample
    for k in range(res.z.shape[0]):
        tau = ctrl.step(k * TS, res.z[k])
        assert tau == per_sample[k]


def test_python_loop_matches_the_compiled_loop(rig):
    model, sensors, ctrl, res, _ = rig
    py = fa.simulate(fa.FlexiblePlant(model), ctrl, 0.5, x0=model.rest_state(0.02),
                     force_python=True)
    n = py.t.size
    np.testing.assert_allclose(py.y, res.y[:n], rtol=0, atol=1e-12 * np.abs(res.y).max())
    # the last record of the short run holds its last torque; the long run has moved on
    np.testing.assert_allclose(py.tau[:-1], res.tau[:n - 1], rtol=0, atol=1e-9)


def test_from_statespace_runs_a_python_control_design(rig):
    model, sensors, ctrl, res, (Ac, Bc, Bw, Cc, Dc) = rig
    labels = sensors.labels()
    sys = control.ss(Ac, np.column_stack([Bc, Bw]), Cc, np.column_stack([Dc, [0.0]]), TS,
                     inputs=labels + ["tau"], outputs=["tau_M"])
    c2 = LinearController.from_statespace(sys, model, sensors, torque_limit=1.91)
    r2 = fa.simulate(fa.FlexiblePlant(model), c2, 0.5, x0=model.rest_state(0.02))
    np.testing.assert_array_equal(r2.tau[:-1], res.tau[:r2.tau.size - 1])
    with pytest.raises(fa.DesignError, match="discrete StateSpace"):
        LinearController.from_statespace(control.ss(Ac, Bc, Cc, Dc), model, sensors)
    with pytest.raises(fa.DesignError, match="inputs"):
        LinearController.from_statespace(control.ss(Ac, Bc[:, :2], Cc, Dc[:, :2], TS),
                                         model, sensors)


def test_feedforward_tables_and_the_delay():
    """With zero gains the block is the feedforward table alone; a one-sample delay
    shifts it by one sample on the plant."""
    model = fa.ArmModel(P, 2)
    sensors = SensorSet.rig(delay=1)
    tff = np.linspace(0.0, 0.1, 50)
    ff = Feedforward(tau=tff)
    c = LinearController(model, np.zeros((1, 1)), np.zeros((1, 4)), np.zeros((1, 1)),
                         np.zeros((1, 4)), TS, sensors, feedforward=ff)
    res = fa.simulate(fa.FlexiblePlant(model), c, 0.08)
    per = res.tau[:-1]
    assert per[0] == 0.0
    np.testing.assert_array_equal(per[1:50], tff[:49])
    assert np.all(per[51:] == tff[-1])          # the table holds its last row
    with pytest.raises(fa.ConfigError, match="the controller reads"):
        fa.simulate(fa.FlexiblePlant(model), c, 0.01, sensor=SensorSet.rig())


def test_a_scenario_runs_a_python_control_design_from_a_file(rig, tmp_path):
    """[controller] type = "statespace" reads a .npz (A, B, C, D, dt, input_labels) that a
    python-control design was saved to, and runs it behind the scenario's [sensors]: the
    same torques as the same system built in Python; bad files get one-line errors."""
    from flexarm.scenario import build, resolve

    model, sensors, ctrl, res, (Ac, Bc, Bw, Cc, Dc) = rig
    labels = sensors.labels()
    B = np.column_stack([Bc, Bw])
    D = np.column_stack([Dc, [0.0]])
    np.savez(tmp_path / "lqg.npz", A=Ac, B=B, C=Cc, D=D, dt=TS,
             input_labels=np.array(labels + ["tau"]))
    raw = {"controller": {"type": "statespace", "file": "lqg.npz", "torque_limit": 1.91},
           "sensors": {"ideal": False, "seed": 3},
           "simulation": {"duration": 0.5, "theta_J0": 0.02}}
    sc = build(resolve(raw, tmp_path))
    r2 = sc.run()
    np.testing.assert_array_equal(r2.tau[:-1], res.tau[:r2.tau.size - 1])
    np.savez(tmp_path / "bad.npz", A=Ac, B=B, C=Cc)
    raw["controller"]["file"] = "bad.npz"
    with pytest.raises(fa.ConfigError, match=r"controller.file = .*has no array 'D'"):
        build(resolve(raw, tmp_path))
    np.savez(tmp_path / "dt.npz", A=Ac, B=B, C=Cc, D=D, dt=2 * TS)
    raw["controller"]["file"] = "dt.npz"
    with pytest.raises(fa.ConfigError, match="differs from controller.sample_time"):
        build(resolve(raw, tmp_path))
    raw["controller"]["file"] = "missing.npz"
    with pytest.raises(fa.ConfigError, match="cannot be read"):
        build(resolve(raw, tmp_path))
