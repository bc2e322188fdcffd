"""The stiff hub servo (flexarm.control.hub_loop): its gains, its block against the law
written out sample by sample, its errors, and what it does on the full plant (the study
of docs/rig.md, "A stiff hub servo")."""

import numpy as np
import pytest

import flexarm as fa
from flexarm.arm import SensorSet, SensorSpec
from flexarm.control import analysis
from flexarm.control.hub_loop import hub_gains, hub_loop_blocks
from flexarm.errors import ConfigError

P = fa.TABLE_I
MODEL = fa.ArmModel(P, 2)
RIG = SensorSet.rig()
TS = 1e-3


def test_gains_place_four_poles_at_minus_omega0():
    """M_s s^4 + K_d s^3 + K_p s^2 + K_i s + K_ii = M_s (s + omega_0)^4, coefficient by
    coefficient (exact arithmetic up to rounding: 1e-12 relative)."""
    Ms, w0 = MODEL.slow_inertia, 80.0
    got = np.array([Ms, *hub_gains(Ms, w0)])
    want = Ms * np.poly([-w0] * 4)
    np.testing.assert_allclose(got, want, rtol=1e-12)


@pytest.mark.parametrize("anti_windup", [0.0, 0.05])
def test_block_is_the_law_sample_by_sample(anti_windup):
    """The (A, B, Bw, C, D) block against the law of the module docstring in plain Python,
    on random channel errors and a torque limit that cuts some samples."""
    rng = np.random.default_rng(3)
    w0 = 80.0
    A, B, Bw, C, D = hub_loop_blocks(MODEL, RIG, w0, TS, anti_windup=anti_windup)
    N = P.gear_ratio
    Kd, Kp, Ki, Kii = (g / N for g in hub_gains(MODEL.slow_inertia, w0))
    xi = np.zeros(3)
    I = II = m_prev = 0.0
    for _ in range(200):
        e = rng.normal(size=4) * np.array([1e-2, 1e-4, 1e-5, 1e-2])
        v = float(C[0] @ xi + D[0] @ e)
        m = e[0] / N
        v_ref = -(Kd * (m - m_prev) / TS + Kp * e[1] + Ki * I + Kii * II)
        assert v == pytest.approx(v_ref, rel=1e-9, abs=1e-12)
        w = float(np.clip(v, -0.05, 0.05))          # the torque after a limit
        xi = A @ xi + B @ e + Bw * w
        II += TS * I
        I += TS * e[1] + (anti_windup / Ki) * (w - v)
        m_prev = m
        np.testing.assert_allclose(xi, [I, II, m_prev], rtol=1e-9, atol=1e-15)


def test_refuses_sensor_sets_without_both_encoders_and_bad_rates():
    no_motor = SensorSet((SensorSpec("joint_encoder", counts_per_rev=2**20),
                          SensorSpec("strain_gauge", noise_std=1e-6)))
    with pytest.raises(ConfigError, match="motor_encoder"):
        hub_loop_blocks(MODEL, no_motor, 80.0, TS)
    with pytest.raises(ConfigError, match="ideal"):
        hub_loop_blocks(MODEL, fa.Sensor(), 80.0, TS)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ConfigError, match="omega_0"):
            hub_loop_blocks(MODEL, RIG, bad, TS)


def test_on_the_many_mode_plant_the_second_clamped_mode_limits_the_servo():
    """docs/rig.md, "A stiff hub servo": on the n = 8 plant with modal damping 0.001 the
    sampled loop is stable at omega_0 = 80 rad/s (radius 0.999993, measured) and unstable
    at 100 rad/s (1.000177), through the second clamped beam mode near 197 rad/s."""
    pm = fa.ArmModel(P.replace(modal_damping=0.001), 8)
    radius = {}
    for w0 in (80.0, 100.0):
        _, z, _ = analysis.block_closed_loop(hub_loop_blocks(MODEL, RIG, w0, TS), TS, RIG, pm)
        radius[w0] = float(np.abs(z).max())
        if w0 == 100.0:
            s = np.log(z[np.argmax(np.abs(z))].astype(complex)) / TS
            assert 150.0 < abs(s.imag) < 250.0
    assert radius[80.0] < 1.0 < radius[100.0]
