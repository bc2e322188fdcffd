"""The sampled-data closed loop: timing of the zero-order hold, compiled vs Python loop,
the rigid (slow) plant, divergence reports, disturbance entry points and the sensor."""

from __future__ import annotations

import re

import numpy as np
import pytest

import flexarm as fa
from flexarm import (
    PD,
    SMC,
    ArmModel,
    Composite,
    ComputedTorque,
    ConfigError,
    Disturbance,
    FastFeedback,
    FlexiblePlant,
    FuzzySMC,
    OpenLoop,
    Quintic,
    Recorder,
    RigidPlant,
    Sensor,
    SimulationDiverged,
    Sine,
    simulate,
)

MODEL = ArmModel(n_modes=2)
N = MODEL.params.gear_ratio
MS = MODEL.slow_inertia
GENTLE = Sine(amplitude=0.3, frequency=0.5)  # a reference the flexible arm can follow


class Logger:
    """A duck-typed controller (runs in the Python loop): logs every call."""

    def __init__(self, law, sample_time=1e-3):
        self.law = law
        self.sample_time = sample_time
        self.calls = []
        self.resets = 0

    def reset(self):
        self.resets += 1
        self.calls = []

    def step(self, t, y):
        self.calls.append((t, np.array(y, copy=True)))
        return self.law(t, y)


def _step_table(t, y):
    return 0.0 if t < 0.0105 else 0.01


# --- zero-order hold timing ---------------------------------------------------------------
@pytest.mark.parametrize("force_python", [False, True])
def test_zoh_timing_open_loop(force_python):
    """A table step between samples (t = 0.0105) is applied from the next sample, 0.011,
    and held over the sample; 4000 Hz records 4 points per 1 ms sample."""
    ctrl = OpenLoop([0.0, 0.0105], [0.0, 0.01], MODEL, sample_time=1e-3)
    res = simulate(FlexiblePlant(MODEL), ctrl, 0.02, recorder=Recorder(4000.0),
                   force_python=force_python)
    assert res.success
    assert len(res.t) == 20 * 4 + 1  # 4 per sample plus the final state
    np.testing.assert_allclose(res.t, np.arange(81) * 0.25e-3, rtol=0, atol=1e-15)
    per_sample = res.tau[:80].reshape(20, 4)
    assert np.all(per_sample == per_sample[:, :1])  # constant within each sample
    first = int(np.argmax(res.tau != 0.0))
    assert res.t[first] == pytest.approx(0.011, abs=1e-15)
    assert np.all(res.tau[:first] == 0.0) and np.all(res.tau[first:] == 0.01)
    assert first == 44  # sample 11, first record of it
    # the plant responds only after the torque is applied
    assert np.all(res.y[: first + 1, 4] == 0.0) and res.y[first + 1, 4] > 0.0


def test_controller_called_once_per_sample_at_k_ts():
    law = Logger(_step_table)
    res = simulate(FlexiblePlant(MODEL), law, 0.02, recorder=Recorder(4000.0))
    assert law.resets == 1
    times = [t for t, _ in law.calls]
    assert times == [k * 1e-3 for k in range(20)]  # exactly k Ts, once each
    # the logged measurement is the state at the sample (ideal sensor)
    for k, (_, y) in enumerate(law.calls):
        np.testing.assert_array_equal(y, res.y[4 * k])
    # the same torques as the compiled OpenLoop table
    ref = simulate(FlexiblePlant(MODEL), OpenLoop([0.0, 0.0105], [0.0, 0.01], MODEL), 0.02,
                   recorder=Recorder(4000.0))
    np.testing.assert_array_equal(res.tau, ref.tau)
    np.testing.assert_allclose(res.y, ref.y, rtol=0, atol=1e-15)


def test_record_rate_below_sample_rate():
    law = Logger(lambda t, y: 1e-3 * np.sin(100 * t))
    res = simulate(FlexiblePlant(MODEL), law, 0.02, recorder=Recorder(500.0))
    assert len(law.calls) == 20
    np.testing.assert_allclose(res.t, np.arange(11) * 2e-3, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(res.tau[:-1], [law.law(2e-3 * k, None) for k in range(10)])


# --- compiled loop == Python loop ---------------------------------------------------------
def _composite_fast_sampled():
    # the continuous LQR fast gain needs Ts <= 2e-4 s: at 1 ms the sampled fast loop is
    # unstable (the gear mode at ~5200 rad/s is above the Nyquist rate)
    slow = FuzzySMC.design(MODEL, GENTLE, lam=5.0, sample_time=2e-4)
    return Composite(slow, FastFeedback.lqr(MODEL))


LAWS = {
    "smc": lambda: SMC(MODEL, GENTLE, lam=10.0, gain=2.0),
    "smc_boundary": lambda: SMC(MODEL, GENTLE, lam=5.0, gain=2.0, boundary_layer=0.5),
    "composite_fsmc_lqr": _composite_fast_sampled,
}


@pytest.mark.parametrize("name", list(LAWS))
def test_compiled_and_python_loops_agree(name):
    ctrl = LAWS[name]()
    dist = Disturbance(amplitude=2.0, frequency=1.0)
    sensor = Sensor(quantization=(1e-4, 1e-5), noise_std=1e-6, seed=3)
    a = simulate(FlexiblePlant(MODEL), ctrl, 0.5, disturbance=dist, sensor=sensor)
    b = simulate(FlexiblePlant(MODEL), ctrl, 0.5, disturbance=dist, sensor=sensor,
                 force_python=True)
    assert a.success and b.success, (a.message, b.message)
    assert a.t[-1] == pytest.approx(0.5)
    assert np.abs(a.u_tip).max() > 1e-3  # the flexible states do move
    # same kernels, same order of operations: identical to rounding (1e-12)
    np.testing.assert_allclose(a.t, b.t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.y, b.y, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(a.tau, b.tau, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(a.ref, b.ref, rtol=1e-12, atol=1e-12)


# --- rigid plant: the slow model, analytically --------------------------------------------
def _rigid_recursion(law, ref, x0_th, x0_dth, Ts, n):
    """Piecewise-constant acceleration between samples: the exact rigid-model solution."""
    th, dth = x0_th, x0_dth
    out = [(th, dth)]
    for k in range(n):
        t = k * Ts
        r, dr, ddr = (float(v) for v in ref(t))
        a = N * law(th - r, dth - dr, ddr) / MS
        th, dth = th + dth * Ts + 0.5 * a * Ts**2, dth + a * Ts
        out.append((th, dth))
    return np.array(out)


def _ct(e, de, ddr, kp=400.0, kd=40.0):
    return MS / N * (ddr - kd * de - kp * e)


def _smc(e, de, ddr, lam=70.0, gain=22.0):
    return MS / N * (ddr - lam * de - gain * np.sign(de + lam * e))


@pytest.mark.parametrize("kind", ["ct", "smc"])
def test_rigid_plant_is_the_exact_slow_model(kind):
    """RK4 integrates constant acceleration exactly, so the loop on the rigid plant must
    reproduce the hand recursion with ddtheta = N tau / (I_0 + N^2 J_M) to rounding."""
    ref = Sine()  # the paper's 2 sin(2 pi t)
    r0, dr0, _ = (float(v) for v in ref(0.0))
    x0 = MODEL.rest_state(r0)
    x0[MODEL.layout.dtheta_J] = dr0
    x0[MODEL.layout.dtheta_M] = N * dr0
    ctrl = ComputedTorque(MODEL, ref) if kind == "ct" else SMC(MODEL, ref, lam=70.0, gain=22.0)
    res = simulate(RigidPlant(MODEL), ctrl, 1.0, x0=x0)
    assert res.success
    law = _ct if kind == "ct" else _smc
    exact = _rigid_recursion(law, ref, r0, dr0, 1e-3, 1000)
    np.testing.assert_allclose(res.y[:, 1], exact[:, 0], rtol=0, atol=1e-11)
    np.testing.assert_allclose(res.y[:, MODEL.layout.dtheta_J], exact[:, 1], rtol=0, atol=1e-9)
    # rigid: theta_M = N theta_J (integrated separately: rounding over 4000 steps)
    np.testing.assert_allclose(res.y[:, 0], N * res.y[:, 1], rtol=0, atol=1e-10 * N)
    assert np.all(res.y[:, MODEL.layout.q] == 0.0)


def test_rigid_computed_torque_error_is_the_zoh_lag():
    """Computed torque on the exact model from the reference's initial state: the only
    error is the hold, a lag of Ts/2 on the feedforward: |e| -> (Ts/2) max|dddr| / kp
    (2 sin(2 pi t): 6.2e-4 rad at 1 ms; measured 5.6e-4), first order in Ts."""
    ref = Sine()
    r0, dr0, _ = (float(v) for v in ref(0.0))
    x0 = MODEL.rest_state(r0)
    x0[MODEL.layout.dtheta_J] = dr0
    x0[MODEL.layout.dtheta_M] = N * dr0
    jerk = 2.0 * (2 * np.pi) ** 3
    errs = {}
    for Ts in (1e-3, 1e-4):
        res = simulate(RigidPlant(MODEL), ComputedTorque(MODEL, ref, kp=400.0, kd=40.0,
                                                         sample_time=Ts), 2.0, x0=x0)
        errs[Ts] = np.abs(res.error).max()
        bound = 0.5 * Ts * jerk / 400.0
        assert 0.8 * bound < errs[Ts] < 1.1 * bound
    assert errs[1e-4] / errs[1e-3] == pytest.approx(0.1, rel=0.1)


# --- divergence ---------------------------------------------------------------------------
def test_paper_smc_diverges_on_the_flexible_plant():
    """lambda = 70, gain 22 on the full two-mode arm at 2 sin(2 pi t): the loop is
    unstable (NOTES 6); the run stops with status -1 and says when and which state.
    On the paper's plant model: with "stiffened" the geometric stiffening keeps the
    (violently oscillating) beam inside the divergence bounds."""
    model = ArmModel(n_modes=2, nonlinearity="paper")
    ctrl = SMC(model, Sine(), lam=70.0, gain=22.0)
    res = simulate(FlexiblePlant(model), ctrl, 2.0)
    assert res.status == -1 and not res.success
    m = re.search(r"diverged at t = ([0-9.eE+-]+) s: (.+?) = ([0-9.eE+-]+) \(limit", res.message)
    assert m, res.message
    t_bad = float(m.group(1))
    assert 0.0 < t_bad < 2.0
    assert res.t[-1] < t_bad  # records stop at the failing sample
    assert m.group(2) in model.layout.names() + ["gear deflection delta"]
    assert "\n" not in res.message
    with pytest.raises(SimulationDiverged) as info:
        simulate(FlexiblePlant(model), ctrl, 2.0, raise_on_divergence=True)
    assert str(info.value) == res.message
    assert info.value.t == pytest.approx(t_bad, rel=1e-3)
    assert info.value.state.shape == (model.layout.size,)
    np.testing.assert_array_equal(info.value.state, res.info["x_final"])
    # the Python loop reports the same
    py = simulate(FlexiblePlant(model), ctrl, 2.0, force_python=True)
    assert py.status == -1 and py.message == res.message


def test_non_finite_state_is_divergence():
    law = Logger(lambda t, y: np.inf if t > 0.003 else 0.0)
    res = simulate(FlexiblePlant(MODEL), law, 0.02)
    assert res.status == -1
    assert "diverged at t = 0.005 s" in res.message


# --- disturbance entry points -------------------------------------------------------------
DIST = {"amplitude": 20.0, "frequency": 1.3, "phase": 0.4, "offset": 0.5}


@pytest.mark.parametrize("entry, factor", [("acceleration", 1.0), ("joint_torque", 1 / MS),
                                           ("motor_torque", N / MS)])
def test_rigid_disturbance_entries(entry, factor):
    d = Disturbance(entry=entry, **DIST)
    t, tau = 0.7, 0.012
    E = 20.0 * np.sin(1.3 * t + 0.4) + 0.5
    assert d(t) == pytest.approx(E, rel=1e-15)
    x = MODEL.rest_state(0.3)
    x[MODEL.layout.dtheta_J] = 0.8
    x[MODEL.layout.dtheta_M] = 80.0
    out = RigidPlant(MODEL).rhs(t, x, tau, d)
    acc = N * tau / MS + factor * E
    assert out[MODEL.layout.dtheta_J] == pytest.approx(acc, rel=1e-14)
    assert out[MODEL.layout.dtheta_M] == pytest.approx(N * acc, rel=1e-14)
    assert out[1] == 0.8 and out[0] == pytest.approx(80.0, rel=1e-15)
    assert np.all(out[MODEL.layout.q] == 0.0) and np.all(out[MODEL.layout.dq] == 0.0)
    no = RigidPlant(MODEL).rhs(t, x, tau)
    assert no[MODEL.layout.dtheta_J] == pytest.approx(N * tau / MS, rel=1e-15)


def test_flexible_disturbance_entries_match_the_model():
    """On the full plant: motor torque E, hub torque E, and acceleration as M_s E / N."""
    t, tau = 0.7, 0.012
    E = 20.0 * np.sin(1.3 * t + 0.4) + 0.5
    rng = np.random.default_rng(0)
    x = rng.normal(scale=[0.5, 0.005, 0.01, 0.001, 5.0, 0.05, 0.1, 0.01])
    x[0] += N * x[1]
    plant = FlexiblePlant(MODEL)
    cases = {"motor_torque": MODEL.rhs(t, x, tau + E),
             "joint_torque": MODEL.rhs(t, x, tau, E),
             "acceleration": MODEL.rhs(t, x, tau + MS * E / N)}
    for entry, expected in cases.items():
        got = plant.rhs(t, x, tau, Disturbance(entry=entry, **DIST))
        np.testing.assert_allclose(got, expected, rtol=1e-11, atol=1e-9)


def test_bad_disturbance_entry():
    with pytest.raises(ConfigError, match="disturbance.entry"):
        Disturbance(entry="gravity")


# --- sensor -------------------------------------------------------------------------------
def _noisy_run(seed, std=1e-3):
    law = Logger(lambda t, y: 0.01 * np.sin(50 * t))
    res = simulate(FlexiblePlant(MODEL), law, 0.05, sensor=Sensor(noise_std=std, seed=seed))
    return law, res


def test_sensor_noise_is_seeded():
    a, ra = _noisy_run(7)
    b, _ = _noisy_run(7)
    c, _ = _noisy_run(8)
    ya = np.array([y for _, y in a.calls])
    yb = np.array([y for _, y in b.calls])
    yc = np.array([y for _, y in c.calls])
    np.testing.assert_array_equal(ya, yb)
    assert np.abs(ya - yc).max() > 1e-4
    # the noise added is the seeded standard normal stream times std, per sample & state
    noise = np.random.default_rng(7).standard_normal((50, MODEL.layout.size)) * 1e-3
    np.testing.assert_allclose(ya - ra.y[:50], noise, rtol=0, atol=1e-12)


def test_sensor_noise_per_state():
    std = np.array([0.0, 1e-4, 0, 0, 1e-2, 0, 0, 0])
    law = Logger(lambda t, y: 0.0)
    res = simulate(FlexiblePlant(MODEL), law, 0.01, sensor=Sensor(noise_std=tuple(std), seed=1))
    d = np.array([y for _, y in law.calls]) - res.y[:10]
    assert np.all(d[:, std == 0] == 0.0)
    assert np.all(d[:, std > 0] != 0.0)


def test_sensor_quantization_rounds_the_encoder_angles():
    qm, qj = 0.01, 2e-4
    law = Logger(lambda t, y: 0.05)
    res = simulate(FlexiblePlant(MODEL), law, 0.1, sensor=Sensor(quantization=(qm, qj)))
    y = np.array([y for _, y in law.calls])
    x = res.y[:100]
    np.testing.assert_array_equal(y[:, 0], np.round(x[:, 0] / qm) * qm)
    np.testing.assert_array_equal(y[:, 1], np.round(x[:, 1] / qj) * qj)
    np.testing.assert_array_equal(y[:, 2:], x[:, 2:])  # only the angles are quantised
    assert np.abs(y[:, :2] - x[:, :2]).max(axis=0) == pytest.approx([qm / 2, qj / 2], rel=0.2)
    assert len(np.unique(y[:, 1])) < len(np.unique(x[:, 1]))


def test_sensor_quantization_in_compiled_loop():
    """The compiled loop quantises the same way: a PD law sees the rounded angles."""
    sensor = Sensor(quantization=(0.0, 0.05))  # coarse: theta_J steps in 0.05 rad
    ctrl = PD(MODEL, Quintic(0.0, 0.2, 0.0, 0.2), kp=10.0, kd=1.0)
    a = simulate(FlexiblePlant(MODEL), ctrl, 0.3, sensor=sensor)
    b = simulate(FlexiblePlant(MODEL), ctrl, 0.3, sensor=sensor, force_python=True)
    c = simulate(FlexiblePlant(MODEL), ctrl, 0.3)
    np.testing.assert_allclose(a.y, b.y, rtol=1e-12, atol=1e-12)
    assert np.abs(a.y - c.y).max() > 1e-4  # quantisation changes the loop


def test_a_python_controller_run_is_measured_against_its_reference():
    """A plain-Python controller (sample_time, reset, step and a flexarm reference) runs
    through the Python loop; its run records the reference as the compiled loop does, so
    the metrics measure it (they once saw zeros, and a 115 deg error)."""
    import flexarm as fa
    from flexarm.control.laws import ComputedTorque
    from flexarm.sim.metrics import run_metrics

    model = fa.ArmModel(n_modes=2)
    law = ComputedTorque(model, fa.Sine(0.2, 0.5))

    class Plain:
        sample_time = law.sample_time
        reference = law.reference

        def reset(self):
            law.reset()

        def step(self, t, z):
            return law.step(t, z)

    plant = fa.RigidPlant(model)
    ref_run = fa.simulate(plant, law, 1.0)
    py_run = fa.simulate(plant, Plain(), 1.0)
    np.testing.assert_array_equal(py_run.ref, ref_run.ref)
    np.testing.assert_allclose(py_run.y, ref_run.y, rtol=0, atol=1e-12)
    m_py, m_c = run_metrics(py_run, 0.5), run_metrics(ref_run, 0.5)
    assert m_py["max_abs_error_deg"] == pytest.approx(m_c["max_abs_error_deg"], rel=1e-9)
    assert m_py["max_abs_error_deg"] < 1.0


def test_a_run_in_chunks_is_the_run_in_one(monkeypatch):
    """The compiled loop runs in chunks (progress, memory): the torque held, the one
    pending with a delay and the accelerometer's dx/dt pass from chunk to chunk, so a
    run cut every 37 ms equals the run in one piece bit for bit (the rig's sensors with
    a delay and a stuck channel, whose sample index is the run's, not the chunk's)."""
    from flexarm.arm import SensorSet
    from flexarm.control.rig import RigTask, design_rig
    from flexarm.sim import loop

    model = fa.ArmModel(fa.TABLE_I, 2)
    sensors = SensorSet.rig(delay=1, joint_encoder={"stuck_at": 0.2},
                            accelerometer={"outlier_rate": 30.0, "outlier_size": 5.0})
    ctrl, _ = design_rig(model, sensors, RigTask.rest_to_rest(duration=3.5))
    E = fa.Disturbance(20.0, 1.0, entry="acceleration")
    runs = []
    for seconds in (10.0, 0.037):
        monkeypatch.setattr(loop, "CHUNK_SECONDS", seconds)
        runs.append(fa.simulate(fa.FlexiblePlant(model), ctrl, 0.4, E,
                                recorder=fa.Recorder(500)))
    a, b = runs
    for name in ("t", "y", "tau", "ref", "z"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.info["controller_status"] == b.info["controller_status"]


def test_progress_on_stderr_for_a_long_run(monkeypatch, capsys):
    """A run that takes more than PROGRESS_AFTER wall seconds shows a bar on stderr
    (forced here with progress=True and the threshold at 0); the default shows none."""
    from flexarm.sim import loop

    model = fa.ArmModel(fa.TABLE_I, 2)
    ctrl = fa.OpenLoop([0.0], [0.0], model)
    monkeypatch.setattr(loop, "PROGRESS_AFTER", 0.0)
    monkeypatch.setattr(loop, "CHUNK_SECONDS", 0.05)
    fa.simulate(fa.FlexiblePlant(model), ctrl, 0.5, progress=True)
    assert "simulating" in capsys.readouterr().err
    fa.simulate(fa.FlexiblePlant(model), ctrl, 0.5)
    assert capsys.readouterr().err == ""


def test_a_record_that_cannot_fit_is_refused_before_the_run(monkeypatch):
    """The record's size is known before the run: more than 80 % of the free memory is
    refused in one line naming the duration and the record rate."""
    from flexarm.sim import loop

    model = fa.ArmModel(fa.TABLE_I, 2)
    monkeypatch.setattr(loop, "_available_bytes", lambda: 10_000_000)
    with pytest.raises(fa.ConfigError) as err:
        fa.simulate(fa.FlexiblePlant(model), fa.OpenLoop([0.0], [0.0], model), 100.0)
    msg = str(err.value)
    assert "\n" not in msg and "simulation.duration = 100 s" in msg \
        and "simulation.record_rate = 1000 Hz" in msg
