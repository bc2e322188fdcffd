"""The rig's sensors: what each channel reads, its quantisation and noise statistics, and
the compiled measurement against the Python one."""

import numpy as np
import pytest

import flexarm as fa
from flexarm.arm import SensorSet, SensorSpec
from flexarm.arm import kernel as pk

P = fa.TABLE_I


def _state(model, rng, tip=0.1):
    x = model.rest_state(rng.uniform(-2, 2))
    n = model.n_modes
    x[2:2 + n] = rng.normal(size=n) * tip / np.abs(model.modes.tip).sum()
    x[0] += rng.normal() * 1e-3
    x[n + 2:] = rng.normal(size=n + 2) * np.r_[300.0, 3.0, np.full(n, 2.0)]
    return x


def test_default_rig_channels_and_their_error_variance():
    s = SensorSet.rig()
    assert s.labels() == ["theta_M", "theta_J", "root_strain", "tip_acceleration"]
    assert s.units() == ["rad", "rad", "1", "m/s^2"]
    steps = 2 * np.pi / np.array([2.0**17, 2.0**20])
    np.testing.assert_allclose(s.resolution[:2], steps, rtol=1e-15)
    np.testing.assert_allclose(np.diag(s.covariance()),
                               [steps[0]**2 / 12, steps[1]**2 / 12, 1e-12, 1e-4], rtol=1e-12)


@pytest.mark.parametrize("nl", ["elastica", "stiffened", "linear"])
def test_compiled_measurement_equals_the_python_one(nl):
    """The compiled channels (a simulation's recorded z) equal SensorSet.measure on the
    recorded state, with the same noise row and the torque held over the sample before:
    to rounding for the linear channels and 1e-12 relative for the accelerometer."""
    model = fa.ArmModel(P, 2, nl)
    sensors = SensorSet.rig(strain_gauge={"position": 0.05}, seed=4)
    ctrl = fa.OpenLoop([0.0, 0.05, 0.12], [0.2, -0.15, 0.05], model)
    res = fa.simulate(fa.FlexiblePlant(model), ctrl, 0.2, fa.Disturbance(5.0, 3.0),
                      sensor=sensors, recorder=fa.Recorder(1000))
    assert res.z.shape == (200, 4) and res.z_labels[2] == "strain_at_0.05m"
    noise = sensors.noise_array(200)
    for k in (0, 1, 37, 150, 199):
        held = res.tau[k - 1] if k else 0.0
        ref = sensors.measure(model, res.y[k], held, noise[k])
        np.testing.assert_allclose(res.z[k, :3], ref[:3], rtol=1e-14, atol=1e-18)
        # the Python accelerometer: ArmModel's own accelerations, with the disturbance
        # at its entry (acceleration level: the motor torque M_s E / N)
        d = fa.Disturbance(5.0, 3.0)(k * 1e-3) * model.slow_inertia / model.params.gear_ratio
        a = model.tip_acceleration(res.y[k], held + d) + noise[k, 3]
        assert res.z[k, 3] == pytest.approx(a, rel=1e-12, abs=1e-12)


def test_quantisation_and_noise_statistics():
    """Encoders read whole counts (the error is uniform over one count: mean 0, rms
    step / sqrt(12) within 3 % over 20,000 states); the gauge and the accelerometer carry
    seeded Gaussian noise of their rms (3 %), independent of each other."""
    model = fa.ArmModel(P, 2)
    s = SensorSet.rig(seed=11)
    rng = np.random.default_rng(0)
    m = 20000
    X = np.array([_state(model, rng) for _ in range(200)])
    noise = s.noise_array(m)
    err = np.empty((m, 4))
    for i in range(m):
        x = X[i % 200].copy()
        x[:2] += rng.uniform(-1, 1, 2) * 1e-3   # spread over many counts
        exact = s.exact(model, x)
        err[i] = s.measure(model, x, 0.0, noise[i]) - exact
    steps = s.resolution[:2]
    counts = (s.measure(model, X[0]) [:2]) / steps
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
    for j in range(2):
        assert np.abs(err[:, j]).max() <= 0.5 * steps[j] * (1 + 1e-9)
        assert abs(err[:, j].mean()) < 0.03 * steps[j]
        assert err[:, j].std() == pytest.approx(steps[j] / np.sqrt(12), rel=0.03)
    assert err[:, 2].std() == pytest.approx(1e-6, rel=0.03)
    assert err[:, 3].std() == pytest.approx(0.01, rel=0.03)
    assert abs(np.corrcoef(err[:, 2], err[:, 3])[0, 1]) < 0.03
    # seeded: the same seed, the same noise
    np.testing.assert_array_equal(noise, SensorSet.rig(seed=11).noise_array(m))
    assert not np.array_equal(noise, SensorSet.rig(seed=12).noise_array(m))


def test_the_linearised_channels_are_the_statespace_outputs():
    model = fa.ArmModel(P, 3)
    s = SensorSet.rig()
    C, D = s.linearize(model)
    sys = model.statespace(outputs=s.labels())
    np.testing.assert_allclose(C, np.asarray(sys.C), rtol=1e-13, atol=1e-13)
    assert np.all(D == 0)
    lin = s.kernel(model)[2]
    np.testing.assert_allclose(lin[:3], C[:3], rtol=1e-13, atol=0)


@pytest.mark.parametrize("kw,key", [
    ({"kind": "gyro"}, "sensors.gyro"),
    ({"kind": "strain_gauge", "noise_std": -1.0}, "sensors.strain_gauge.noise_std"),
    ({"kind": "accelerometer", "counts_per_rev": 10}, "sensors.accelerometer.counts_per_rev"),
    ({"kind": "motor_encoder", "counts_per_rev": 1.5}, "sensors.motor_encoder.counts_per_rev"),
    ({"kind": "strain_gauge", "position": -0.1}, "sensors.strain_gauge.position"),
])
def test_bad_sensor_settings_name_the_setting(kw, key):
    with pytest.raises(fa.ConfigError, match=key.replace(".", r"\.")):
        SensorSpec(**kw)


def test_a_law_that_reads_the_state_is_refused_on_the_rig_sensors():
    model = fa.ArmModel(P, 2)
    pd = fa.PD(model, fa.Sine(0.1, 1.0))
    with pytest.raises(fa.ConfigError, match="reads the full state"):
        fa.simulate(fa.FlexiblePlant(model), pd, 0.1, sensor=SensorSet.rig())


def test_tip_kinematics_layout():
    """[L, kind, phi(L), phi'(L), D(L)], and the elastica's node rule after that."""
    model = fa.ArmModel(P, 2, "stiffened")
    ta = pk.tip_kinematics(model)
    assert ta[0] == P.length and ta[1] == pk.TIP_DRAWN_IN
    assert ta.size == 2 + 2 * 2 + 4
    assert pk.tip_kinematics(fa.ArmModel(P, 2, "paper"))[1] == pk.TIP_FLAT
    model = fa.ArmModel(P, 2, "elastica")
    ta = pk.tip_kinematics(model)
    nq = model.link.quadrature.size
    assert ta[1] == pk.TIP_ELASTICA and ta.size == 2 + 2 * 2 + 4 + nq + 2 * nq


def test_scenario_sensors_table():
    """[sensors] absent: the ideal full state (the built-in laws read it); present: the
    rig's channels, all four by default, each with its defaults unless set."""
    from flexarm.scenario import build, resolve

    ctrl = {"type": "pd"}
    assert resolve({"controller": ctrl})["sensors"] == {"ideal": True}
    st = resolve({"controller": ctrl, "sensors": {"seed": 5, "strain_gauge":
                                                  {"position": 0.05}}})
    s = build(st).sensor
    assert isinstance(s, SensorSet) and s.seed == 5
    assert s.labels() == ["theta_M", "theta_J", "strain_at_0.05m", "tip_acceleration"]
    assert s.channels[1].counts_per_rev == 2**20
    st = resolve({"controller": ctrl, "sensors": {"channels": ["joint_encoder"],
                                                  "delay": 1}})
    assert build(st).sensor.delay == 1 and build(st).sensor.size == 1


@pytest.mark.parametrize("tab,key", [
    ({"channels": ["gyro"]}, r"sensors\.channels\[0\]"),
    ({"channels": []}, r"sensors\.channels is empty"),
    ({"channels": ["joint_encoder"], "accelerometer": {}}, r"sensors\.accelerometer is set"),
    ({"delay": 2}, r"sensors\.delay = 2 is out of range"),
    ({"strain_gauge": {"noise_std": -1}}, r"sensors\.strain_gauge\.noise_std"),
    ({"motor_encoder": {"bits": 17}}, r"sensors\.motor_encoder\.bits is not a known"),
    ({"ideal": True, "seed": 3}, r"sensors\.seed is not used"),
])
def test_scenario_sensors_errors_name_the_setting(tab, key):
    from flexarm.scenario import resolve

    with pytest.raises(fa.ConfigError, match=key):
        resolve({"controller": {"type": "pd"}, "sensors": tab})
