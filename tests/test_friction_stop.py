"""The planned stop on friction (flexarm.control.friction_stop) against physics and
independent computations: the locked chain's modes, its sampled form against DOP853, the
pulse law against an integrated Coulomb slide, the round's steps against its equations,
and the stop off where it should be.  The run's targets are in
tests/test_friction_compensation.py."""

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

import flexarm as fa
from flexarm.arm import SensorSet
from flexarm.control.friction_stop import _chain, _round_matrix, stop_design

P = fa.TABLE_I
MODEL = fa.ArmModel(P, 2)
RIG = SensorSet.rig()
TS = 1e-3


@pytest.fixture(scope="module")
def design():
    return stop_design(MODEL, RIG, TS, 0.5)


def test_the_chain_has_the_motor_locked_modes(design):
    """The observer's chain is the arm with the motor held: its frequencies are the
    model's motor-locked chain frequencies (rtol 1e-10: two eigen-solvers on the same
    matrices); the two below an eighth of the sample rate (19.7 and 197 rad/s, not the
    hub's 5228 rad/s) are cancelled, by a round of 7 steps."""
    np.testing.assert_allclose(design.frequencies,
                               MODEL.chain_frequencies(motor_locked=True), rtol=1e-10)
    assert design.cancelled == 2 and design.steps == 7


def test_the_sampled_chain_follows_the_chain_with_its_input_ramped(design):
    """Over one sample, Ad x + B0 theta_M(0) + B1 theta_M(h) is the chain's motion under
    theta_M ramped linearly between the two, integrated by DOP853 (rtol 1e-9, atol 1e-13:
    the integrator's tolerance on a state of order 1e-3)."""
    M, K, k0 = _chain(MODEL)
    m = M.shape[0]
    Minv = np.linalg.inv(M)
    rng = np.random.default_rng(3)
    x0 = rng.normal(size=2 * m) * 1e-3
    u0, u1 = 100.0, 100.0 + 7e-3

    def f(t, x):
        u = u0 + (u1 - u0) * t / TS
        return np.concatenate([x[m:], -Minv @ (K @ x[:m] + k0 * u)])

    sol = scipy.integrate.solve_ivp(f, (0.0, TS), x0, method="DOP853", rtol=1e-12,
                                    atol=1e-15)
    n = 2 * m
    x1 = design.Ad[:n, :n] @ x0 + design.B0[:n] * u0 + design.B1[:n] * u1
    np.testing.assert_allclose(x1, sol.y[:, -1], rtol=1e-9, atol=1e-13)
    # the hub's offset, the observer's last state, is constant but for its process noise,
    # and only the joint encoder reads it
    assert design.Ad[n, n] == 1.0 and not design.Ad[n, :n].any() and not design.Ad[:n, n].any()
    assert list(design.C[:, n]) == [1.0, 0.0, 0.0]


def test_a_pulse_moves_a_body_on_coulomb_friction_as_the_law_says():
    """P = F/2 + sqrt(F^2/4 + 2 J F d / h^2) for one sample moves a body of inertia J on
    Coulomb friction F by d: a slide integrated by DOP853 to its stop (an event at v = 0),
    relative 1e-8; and the level a step shows, P^2 h^2 / (2 J d + P h^2), is F."""
    J, F, h = P.motor_inertia, 0.02, TS

    def slide(torque):
        return lambda t, y: [y[1], torque / J]

    def stopped(t, y):
        return y[1]

    stopped.terminal, stopped.direction = True, -1
    for d in (3e-4, 5e-3, 4e-2):
        pulse = F / 2 + np.sqrt(F**2 / 4 + 2 * J * F * d / h**2)
        a = scipy.integrate.solve_ivp(slide(pulse - F), (0, h), [0, 0], method="DOP853",
                                      rtol=1e-13, atol=1e-16)
        b = scipy.integrate.solve_ivp(slide(-F), (0, 1.0), a.y[:, -1], method="DOP853",
                                      rtol=1e-13, atol=1e-16, events=stopped)
        moved = b.y_events[0][0][0]
        assert moved == pytest.approx(d, rel=1e-8)
        assert pulse**2 * h**2 / (2 * J * moved + pulse * h**2) == pytest.approx(F, rel=1e-8)


def test_the_rounds_steps_solve_its_equations(design):
    """Made exactly, the round's steps, each the first of the least-norm solution over the
    remaining times with the steps so far taken off the data (the block's rule, from the
    precomputed gains), land the hub on the target and leave the cancelled modes at rest:
    they solve the whole round's equations (to 1e-12 of the data), and they are its
    least-norm solution."""
    nc = design.cancelled
    tau = np.arange(design.steps) * design.spacing * TS
    A = _round_matrix(design.frequencies[:nc], design.shift[:nc], tau)
    rng = np.random.default_rng(5)
    for _ in range(5):
        b = rng.normal(size=A.shape[0]) * 1e-5
        rest = b.copy()
        steps = []
        for j in range(design.steps):
            d = design.gains[j] @ rest
            steps.append(d)
            rest = rest - A[:, j] * d
        steps = np.array(steps)
        np.testing.assert_allclose(A @ steps, b, rtol=0, atol=1e-12 * np.abs(b).max())
        np.testing.assert_allclose(steps, np.linalg.pinv(A) @ b, rtol=1e-9,
                                   atol=1e-12 * np.abs(b).max())


def test_the_spacing_keeps_clear_of_the_second_modes_half_period(design):
    """The spacing rule keeps the round's columns of the second mode apart: the round's
    matrix is well conditioned (cond < 100; at half the second mode's period, 16 ms for
    Table I, it is over 2000), and the round fits twice in the settle time with the
    observer's waits."""
    nc = design.cancelled
    W = design.frequencies[:nc]
    tau = np.arange(design.steps) * design.spacing * TS
    assert np.linalg.cond(_round_matrix(W, design.shift[:nc], tau)) < 100
    half = int(round(np.pi / W[1] / TS))
    bad = np.arange(design.steps) * half * TS
    assert np.linalg.cond(_round_matrix(W, design.shift[:nc], bad)) > 2000
    assert 2 * (design.steps * design.spacing + design.wait) * TS <= 0.5 + 1e-12


def test_no_stop_without_a_motor_encoder_or_a_link_channel():
    """The stop needs the motor's angle and one channel beyond it; without, the design
    leaves it out (None), and a settle time too short for a round leaves it out too."""
    assert stop_design(MODEL, SensorSet.rig(kinds=("joint_encoder", "strain_gauge")), TS,
                       0.5) is None
    assert stop_design(MODEL, SensorSet.rig(kinds=("motor_encoder",)), TS, 0.5) is None
    assert stop_design(MODEL, RIG, TS, 0.1) is None
    d = stop_design(MODEL, SensorSet.rig(kinds=("motor_encoder", "accelerometer")), TS, 0.5)
    assert d is not None and d.channels == (1,)
