"""Paths that shift the hub servo's joint reference (flexarm.control.reference_shift):
the shift is the servo on a moved reference, the plug-in internal model's rule and the
internal model principle, integral force feedback damping the beam, and the errors (the
study of docs/rig.md, "A plug-in internal model and integral force feedback")."""

import numpy as np
import pytest

import flexarm as fa
from flexarm.arm import SensorSet, SensorSpec
from flexarm.control import analysis
from flexarm.control.hub_loop import hub_loop_blocks
from flexarm.control.reference_shift import (
    integral_force_feedback,
    plug_in_resonators,
    shift_reference,
    shift_response,
)
from flexarm.errors import ConfigError

P = fa.TABLE_I
MODEL = fa.ArmModel(P, 2)
RIG = SensorSet.rig()
TS = 1e-3
SERVO = hub_loop_blocks(MODEL, RIG, 80.0, TS)
HARMONICS = [2 * np.pi * k for k in (1, 2, 3)]


@pytest.mark.parametrize("direct", [True, False])
def test_shift_is_the_servo_on_a_moved_reference(direct):
    """The shifted block, sample by sample, against the servo block fed e - rho on its
    joint channel with rho from the shift's own recursion (random F, B_r, G, inputs);
    ``direct=False``: only the servo's state reads e - rho, its output term reads e."""
    rng = np.random.default_rng(5)
    A, B, Bw, C, D = SERVO
    F = 0.5 * rng.normal(size=(2, 2))
    B_r = rng.normal(size=(2, 4))
    G = rng.normal(size=2)
    A2, B2, Bw2, C2, D2 = shift_reference(SERVO, RIG, F, B_r, G, direct=direct)
    x2, xs, r = np.zeros(A2.shape[0]), np.zeros(A.shape[0]), np.zeros(2)
    for _ in range(100):
        z = rng.normal(size=4) * np.array([1e-2, 1e-4, 1e-5, 1e-2])
        zs = z.copy()
        zs[1] -= G @ r
        v2 = float(C2[0] @ x2 + D2[0] @ z)
        vs = float(C[0] @ xs + D[0] @ (zs if direct else z))
        assert v2 == pytest.approx(vs, rel=1e-9, abs=1e-12)
        x2 = A2 @ x2 + B2 @ z + Bw2 * v2
        xs = A @ xs + B @ zs + Bw * vs
        r = F @ r + B_r @ z
        np.testing.assert_allclose(x2, np.concatenate([xs, r]), rtol=1e-9, atol=1e-14)


def test_servo_follows_a_shift_at_the_sine_harmonics():
    """On the nominal model the 80 rad/s servo carries a reference shift to the hub within
    10 % in gain and 5 deg in phase at 1-3 x 1 Hz (its rigid loop gives 1.00-1.04)."""
    T = shift_response(SERVO, RIG, MODEL, TS, HARMONICS)
    np.testing.assert_allclose(np.abs(T), 1.0, atol=0.1)
    assert np.all(np.abs(np.degrees(np.angle(T))) < 5.0)


@pytest.mark.parametrize("direct", [True, False])
def test_resonators_poles_are_placed(direct):
    """The placement puts a pole of the loop at -decay + j omega_k for each resonator, to
    1e-6 /s, at the servo design's 5 /s on five odd harmonics (6 rad/s and more apart,
    where the averaged rule would leave 0.6 /s) and at 1 /s.  The other poles are not
    placed: with the shift on the servo's whole input (``direct``, the design's path) the
    loop is stable on a beam with modal damping 0.001 (on TABLE I's undamped beam the
    servo alone is not: its clamped modes grow slowly); on its integrals alone, with five
    resonators, a real pole leaves the unit circle (1.0009), which is what the designs'
    own stability checks are for."""
    odd = [2 * np.pi * k for k in (1, 3, 5, 7, 9)]
    for omegas, decay in ((HARMONICS, 1.0), (odd, 5.0)):
        blocks = plug_in_resonators(SERVO, RIG, MODEL, TS, omegas, decay, direct=direct)
        _, z, _ = analysis.block_closed_loop(blocks, TS, RIG, MODEL)
        s = np.log(z.astype(complex)) / TS
        for w in omegas:
            assert np.abs(s - (-decay + 1j * w)).min() < 1e-6
        pm = fa.ArmModel(P.replace(modal_damping=0.001), 2)
        _, z, _ = analysis.block_closed_loop(blocks, TS, RIG, pm)
        assert (np.abs(z).max() < 1.0) == (direct or omegas is HARMONICS)


def test_placement_is_the_averaged_rule_for_a_small_decay():
    """One resonator, decay 0.05 /s: the placed gains are the averaged rule's
    2 sigma / |T| (sin arg T, -cos arg T) to 0.2 % of their size (first order in sigma;
    at 0.5 /s they differ by 4 %)."""
    w = 2 * np.pi
    (T,) = shift_response(SERVO, RIG, MODEL, TS, [w])
    for sigma, tol in ((0.05, 2e-3), (0.5, 5e-2)):
        A2 = plug_in_resonators(SERVO, RIG, MODEL, TS, [w], sigma)[0]
        G = -A2[0, 3:5] / SERVO[1][0, 1]      # A2[:nc, nc:] = -outer(B[:, j], G)
        g = 2 * sigma / abs(T)
        averaged = np.array([g * np.sin(np.angle(T)), -g * np.cos(np.angle(T))])
        assert np.abs(G - averaged).max() < tol * np.abs(averaged).max()


def test_internal_model_rejects_a_torque_at_its_frequencies():
    """The internal model principle: with resonators at omega_k, a torque disturbance at
    omega_k leaves no hub motion in the sampled loop's steady state (1e-19 rad per N m,
    rounding), where the servo alone leaves 4e-4 to 3e-3; off them (5 Hz) it stays."""
    Pp, Pg, Cp = analysis.sampled_plant(MODEL, TS, RIG)
    omegas = HARMONICS + [2 * np.pi * 5]

    def gain(blocks):
        Acl, _, n = analysis.block_closed_loop(blocks, TS, RIG, MODEL, (Pp, Pg, Cp))
        b = np.zeros(Acl.shape[0])
        b[:n] = Pg[:, 0]
        eye = np.eye(Acl.shape[0])
        return np.array([abs(Cp[1] @ np.linalg.solve(np.exp(1j * w * TS) * eye - Acl,
                                                     b)[:n]) for w in omegas])

    alone = gain(SERVO)
    with_im = gain(plug_in_resonators(SERVO, RIG, MODEL, TS, HARMONICS, 5.0))
    assert np.all(alone[:3] > 1e-4)
    assert np.all(with_im[:3] < 1e-12)
    assert 0.2 < with_im[3] / alone[3] < 5.0


def test_integral_force_feedback_damps_the_first_beam_mode():
    """On TABLE I's undamped n = 2 beam the first beam mode of the servo's loop has
    damping ratio 6e-4 *negative*; root-strain IFF at 300 and 1000 rad/s per strain gives
    0.07 and 0.24, monotone, and at 300 the loop with modal damping 0.001 is stable on
    n = 2 and n = 8 plants (at 1000 the n = 8 plant's is not: 1.0005)."""
    zetas = []
    for g in (0.0, 300.0, 1000.0):
        blocks = integral_force_feedback(SERVO, RIG, TS, g, 1.0)
        _, z, _ = analysis.block_closed_loop(blocks, TS, RIG, MODEL)
        s = np.log(z.astype(complex)) / TS
        first = s[np.argmin(np.abs(s - 19.8j))]
        zetas.append(-first.real / abs(first))
    assert zetas[0] < 0.0 < 0.05 < zetas[1] < zetas[2]
    blocks = integral_force_feedback(SERVO, RIG, TS, 300.0, 1.0)
    for n in (2, 8):
        pm = fa.ArmModel(P.replace(modal_damping=0.001), n)
        _, z, _ = analysis.block_closed_loop(blocks, TS, RIG, pm)
        assert np.abs(z).max() < 1.0


def test_errors_name_the_setting():
    with pytest.raises(ConfigError, match="decay"):
        plug_in_resonators(SERVO, RIG, MODEL, TS, HARMONICS, 0.0)
    with pytest.raises(ConfigError, match="Nyquist"):
        plug_in_resonators(SERVO, RIG, MODEL, TS, [4000.0], 1.0)
    encoders = SensorSet((SensorSpec("motor_encoder", counts_per_rev=2**17),
                          SensorSpec("joint_encoder", counts_per_rev=2**20)))
    servo = hub_loop_blocks(MODEL, encoders, 80.0, TS)
    with pytest.raises(ConfigError, match="strain_gauge"):
        integral_force_feedback(servo, encoders, TS, 300.0, 1.0)
    with pytest.raises(ConfigError, match="leak"):
        integral_force_feedback(SERVO, RIG, TS, 300.0, -1.0)
    with pytest.raises(ValueError, match="do not fit"):
        shift_reference(SERVO, RIG, np.eye(2), np.zeros((2, 3)), np.zeros(2))
