"""The rig's servo feedback (design_rig(..., feedback="servo")): its rules as stated
(harmonics, decay, the bandwidth's max-min), its loop on every robustness plant, the
sine off nominal, and its one-line errors (docs/rig.md, "The servo feedback")."""

import dataclasses

import numpy as np
import pytest

import flexarm as fa
from flexarm.arm import SensorSet
from flexarm.arm.linear import channel_zeros
from flexarm.control import analysis
from flexarm.control.hub_loop import hub_loop_blocks
from flexarm.control.reference_shift import plug_in_resonators
from flexarm.control.rig import RigRules, RigTask, clamped_frequencies, design_rig
from flexarm.errors import ConfigError, DesignError

P = fa.TABLE_I
MODEL = fa.ArmModel(P, 2)
RIG = SensorSet.rig()
TASK = RigTask.sine(duration=5.0)


@pytest.fixture(scope="module")
def servo():
    return design_rig(MODEL, RIG, TASK, feedback="servo")


def test_clamped_frequencies_are_the_joint_channels_zeros():
    """The hub-held beam's frequencies are the zeros of tau_M -> theta_J (the channel's
    zeros from python-control, 1e-6 relative: two eigenvalue solvers)."""
    z = channel_zeros(MODEL)["theta_J"]
    zj = np.sort(z[z.imag > 0].imag)
    np.testing.assert_allclose(zj, clamped_frequencies(MODEL), rtol=1e-6)


def test_rules_as_stated(servo):
    """S1: the harmonics k x 2 pi whose predicted hub error at the payload range's ends is
    at least one joint-encoder count (2 pi / 2^20 rad) are those in the internal model:
    1, 3, 5, 7, 9 Hz; the even ones carry no torque (the half-wave symmetric sine on the
    odd elastica: below 1e-6 counts, the orbits' numerical floor).  S2: decay 5 / t_join
    = 5 /s.  S3: omega_0 inside [2 omega_cl1, omega_cl2] at the max-min of the least decay
    over the robustness plants (neighbours 3 % away are no better)."""
    ctrl, info = servo
    assert ctrl.name == "rig_servo" and ctrl.kf is None
    wcl = clamped_frequencies(MODEL)
    counts = info["internal_model_error_counts"]
    counts = {int(k): c for k, c in counts.items()}
    assert sorted(counts) == list(range(1, int(wcl[1] / (2 * np.pi)) + 1))
    chosen = [k for k, c in counts.items() if c >= 1.0]
    assert chosen == [1, 3, 5, 7, 9]
    np.testing.assert_allclose(info["internal_model_harmonics"],
                               [2 * np.pi * k for k in chosen])
    assert max(counts[k] for k in counts if k % 2 == 0) < 1e-6
    assert info["internal_model_decay_per_s"] == pytest.approx(5.0)
    w0 = info["servo_omega_0"]
    assert 2 * wcl[0] < w0 < wcl[1]
    K = P.gear_stiffness
    plants = [fa.ArmModel(P.replace(modal_damping=0.001, **ch), 2)
              for ch in ({"tip_mass": 0.15}, {"tip_mass": 0.25},
                         {"gear_stiffness": 0.7 * K}, {"gear_stiffness": 1.5 * K})]

    def least(w):
        bl = hub_loop_blocks(MODEL, RIG, w, 1e-3, anti_windup=1 - np.exp(-w * 1e-3))
        bl = plug_in_resonators(bl, RIG, MODEL, 1e-3, info["internal_model_harmonics"], 5.0)
        out = np.inf
        for pm in plants:
            _, z, _ = analysis.block_closed_loop(bl, 1e-3, RIG, pm)
            s = np.log(z.astype(complex)) / 1e-3
            out = min(out, -s[s.imag > 1e-6].real.max())
        return out

    best = least(w0)
    assert best == pytest.approx(info["servo_least_decay_per_s"], rel=1e-6)
    assert best > 0
    assert least(0.97 * w0) <= best + 1e-6 and least(1.03 * w0) <= best + 1e-6
    with pytest.raises(ValueError, match="no state estimator"):
        ctrl.state_estimate(0)


def test_loop_stable_on_every_robustness_plant(servo):
    """Spectral radius < 1 on n = 2, 4, 8 plants at 0.15 / 0.2 / 0.25 kg and with the
    gear stiffness x0.7 / x1.5, modal damping 0.001 (issue 12, rule 8 of the servo)."""
    ctrl, _ = servo
    K = P.gear_stiffness
    for n in (2, 4, 8):
        for ch in ({"tip_mass": 0.15}, {}, {"tip_mass": 0.25},
                   {"gear_stiffness": 0.7 * K}, {"gear_stiffness": 1.5 * K}):
            pm = fa.ArmModel(P.replace(modal_damping=0.001, **ch), n)
            _, z, _ = analysis.measured_closed_loop(ctrl, pm)
            assert np.abs(z).max() < 1.0, (n, ch)


def test_sine_on_the_full_plant(servo):
    """The elastica plant, rig sensors (seed 0), E(t) on, 5 s: nominal max |e| over
    [1, 5] s <= 0.002 deg (measured 0.00018), at 0.15 and 0.25 kg <= 0.005 deg (issue
    12's targets; measured 0.0034 / 0.0016, the LQG leaves 0.23 / 0.34), peak torque
    <= 0.5 N m."""
    ctrl, _ = servo
    _holds_the_sine_targets(ctrl, peak_torque=0.5)


def _holds_the_sine_targets(ctrl, peak_torque=None):
    """Issue 12's sine targets over [1, 5] s, E(t) on: 0.002 deg nominal, 0.005 deg at
    the payload range's ends."""
    E = fa.Disturbance(20.0, 1.0, entry="acceleration")
    for mass, bound in ((0.2, 0.002), (0.15, 0.005), (0.25, 0.005)):
        pl = fa.FlexiblePlant(fa.ArmModel(P.replace(tip_mass=mass), 2))
        res = fa.simulate(pl, ctrl, 5.0, E)
        assert res.success
        w = res.t >= 1.0
        assert np.degrees(np.abs(res.error[w])).max() <= bound, mass
        if peak_torque is not None:
            assert np.abs(res.tau).max() <= peak_torque


def test_the_servo_with_a_computation_delay():
    """sensors.delay = 1 (the torque computed from z_k applied from t_k+1): the delay is
    in every loop the servo's rules close (the bandwidth search, the internal model's
    pole placement, the harmonic errors) and the feedforward table is shifted by it.
    The issue-24 targets: nominal <= 0.002 deg over [1, 5] s (measured 0.00019), at 0.15
    and 0.25 kg <= 0.005 deg (measured 0.0026 / 0.0024; without the delay 0.0021 /
    0.0019)."""
    ctrl, info = design_rig(MODEL, dataclasses.replace(RIG, delay=1), TASK,
                            feedback="servo")
    assert info["delay"] == 1
    _holds_the_sine_targets(ctrl)


def test_errors_name_the_setting():
    with pytest.raises(DesignError, match="n >= 2"):
        design_rig(fa.ArmModel(P, 1), RIG, TASK, feedback="servo")
    # without a periodic reference there is no internal model, and then no bandwidth
    # keeps every robustness plant stable: the rule says so instead of designing
    with pytest.raises(DesignError, match="without an internal model"):
        design_rig(MODEL, RIG, RigTask.rest_to_rest(), feedback="servo")
    with pytest.raises(ConfigError, match="gear_range"):
        RigRules(gear_range=(1.2, 1.5))
    # S1 needs the orbit at each end of the payload range: none next to the internal
    # resonance (0.2425-0.246 kg)
    with pytest.raises(DesignError, match="at 0.244 kg there is none .controller.rig.payload"):
        design_rig(MODEL, RIG, TASK, RigRules(payload_range=(0.15, 0.244)), "servo")


def test_a_sine_the_servo_cannot_hold_is_refused_and_auto_takes_the_lqg():
    """1 rad at 0.5 Hz: no harmonic leaves an encoder count (the beam follows a slow sine
    nearly quasi-statically), so the servo has no internal model, and without one its loop
    lets a beam mode grow at every bandwidth.  The one-line refusal names the best
    bandwidth, the mode, its growth rate and the plant; an independent loop built here
    from the hub servo's gains at that bandwidth on that plant (analysis.block_closed_loop)
    has that pole growing at that rate (to 2 %).  ``feedback = "auto"`` then designs the
    LQG, which damps the beam, and says why."""
    import re

    task = RigTask.sine(1.0, 0.5, 6.0)
    with pytest.raises(DesignError) as err:
        design_rig(MODEL, RIG, task, feedback="servo")
    msg = str(err.value)
    assert "\n" not in msg and "without an internal model" in msg
    m = re.search(r"at best, ([0-9.]+) rad/s: the mode at ([0-9.]+) rad/s grows at "
                  r"([0-9.e+-]+) /s with (the tip mass at ([0-9.]+) kg|the gear stiffness "
                  r"at x([0-9.]+))", msg)
    assert m is not None, msg
    w0, w_mode, rate = float(m[1]), float(m[2]), float(m[3])
    change = ({"tip_mass": float(m[5])} if m[5] else
              {"gear_stiffness": float(m[6]) * P.gear_stiffness})
    plant = analysis.sampled_plant(MODEL.with_params(modal_damping=0.001, **change), 1e-3,
                                   RIG)
    blocks = hub_loop_blocks(MODEL, RIG, w0, 1e-3, anti_windup=1 - np.exp(-w0 * 1e-3))
    _, z, _ = analysis.block_closed_loop(blocks, 1e-3, RIG, None, plant)
    s = np.log(z.astype(complex)) / 1e-3
    grow = s[(s.imag > 0) & (np.abs(np.abs(s) - w_mode) < 0.01 * w_mode)]
    assert grow.size and grow.real.max() == pytest.approx(rate, rel=0.02)
    ctrl, info = design_rig(MODEL, RIG, task, feedback="auto")
    assert info["feedback"] == "lqg"
    assert info["feedback_rule"].startswith("auto: the LQG (the servo cannot be designed")
