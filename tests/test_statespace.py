"""The linearised arm as a python-control StateSpace with the rig's outputs (issue 11).

Checked against the model's own linearisation and output functions, against a finite
difference of the simulated tip motion, and against hand values of the rigid-body limit:
the low-frequency gains of a beam that is carried round by a steady angular acceleration
(Euler-Bernoulli statics) and the zeros of the collocated and the hub channels.
"""

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

import flexarm as fa
from flexarm.arm.outputs import OUTPUTS

P = fa.TABLE_I
N = P.gear_ratio
L, EI, RHO_A, MP = P.length, P.bending_stiffness, P.rho_a, P.tip_mass
#: the rigid arm's inertia at the joint, from Table I by hand: J_J + rho A L^3/3 + m_p L^2
#: + N^2 J_M = 0.241086 kg m^2
M_S = P.joint_inertia + RHO_A * L**3 / 3 + MP * L**2 + N**2 * P.motor_inertia


def test_states_inputs_outputs_are_named_and_A_B_are_the_linearisation():
    model = fa.ArmModel(P, 2)
    sys = model.statespace()
    A, B = model.linearize()
    assert sys.state_labels == ["theta_M", "theta_J", "q_1", "q_2", "dtheta_M", "dtheta_J",
                                "dq_1", "dq_2"]
    assert sys.input_labels == ["tau_M"]
    assert sys.output_labels == list(OUTPUTS)
    np.testing.assert_array_equal(sys.A, A)
    np.testing.assert_array_equal(sys.B, B)
    assert sys.dt == 0  # continuous


@pytest.mark.parametrize("nl", fa.NONLINEARITIES)
def test_output_rows_are_the_model_outputs(nl):
    """The linear outputs are exact (1e-13 relative); the tip acceleration row is the
    derivative of the nonlinear accelerometer output at rest (central difference, step
    1e-7: agreement 1e-6 relative) and equals L ddtheta_J + ddu_tip by hand.  The tip
    deflection of "elastica", int sin(alpha), is not linear in q: its row is its exact
    linear part phi(L).q, which is the displacement models' tip deflection."""
    model = fa.ArmModel(P, 3, nl)
    sys = model.statespace()
    C, D = np.asarray(sys.C), np.asarray(sys.D)
    rng = np.random.default_rng(3)
    for _ in range(5):
        x = rng.normal(size=model.layout.size) * 1e-3
        y = C @ x
        u = (x[model.layout.q] @ model.modes.tip if nl == "elastica"
             else model.tip_deflection(x))
        ref = [x[0], x[1], u, model.root_strain(x)]
        np.testing.assert_allclose(y[:4], ref, rtol=1e-13, atol=0)
    assert np.all(D[:4] == 0)
    A = np.asarray(sys.A)
    nd = model.n_modes + 2
    hand = L * A[nd + 1] + model.modes.tip @ A[nd + 2:]
    np.testing.assert_allclose(C[4], hand, rtol=1e-12, atol=1e-12 * np.abs(hand).max())
    x0 = model.rest_state()
    for _ in range(3):
        d = rng.normal(size=model.layout.size)
        h = 1e-7
        fd = (model.tip_acceleration(x0 + h * d) - model.tip_acceleration(x0 - h * d)) / (2 * h)
        assert abs(fd - C[4] @ d) <= 1e-6 * abs(C[4]) @ abs(d)
    assert D[4, 0] == 0  # the motor torque reaches the tip only through the gear spring


# "stiffened" (~14 s, its readable link) and "elastica" (~11 s): make test-long
@pytest.mark.parametrize("nl", [pytest.param("elastica", marks=pytest.mark.long),
                                pytest.param("stiffened", marks=pytest.mark.long), "paper"])
def test_tip_acceleration_is_the_second_derivative_of_the_tip_motion(nl):
    """Nonlinear: on a DOP853 trajectory (rtol 1e-12) of a large, fast motion (hub to
    17 rad/s, tip deflected by 25 cm, peak tip acceleration 96 m/s^2), the accelerometer
    output equals the second central difference of the simulated tip position (step
    2e-4 s) projected on the normal of the beam at the tip.  Measured 3.3e-6 of the peak
    (stiffened; 2.2e-6 paper, 3.5e-6 elastica), falling as the step squared (8e-7 at 1e-4 s): the
    difference's own error.  Asserted 2e-5."""
    model = fa.ArmModel(P, 2, nl)

    def torque(t):
        return 0.3 * np.sin(2 * np.pi * 1.5 * t) * (1 - np.cos(2 * np.pi * t)) / 2

    sol = scipy.integrate.solve_ivp(lambda t, x: model.rhs(t, x, torque(t)), (0, 0.8),
                                    model.rest_state(), method="DOP853", rtol=1e-12,
                                    atol=1e-14, dense_output=True)
    h = 2e-4
    worst, peak = 0.0, 0.0
    for t in np.linspace(0.1, 0.75, 14):
        x = sol.sol(t)
        r = [model.tip_position(sol.sol(t + k * h)) for k in (-1, 0, 1)]
        acc = (r[2] - 2 * r[1] + r[0]) / h**2
        # the beam's tangent at the tip, in the plane, from the model's own tip kinematics:
        # the direction of (1 - u'^2/2, u') (stiffened), (1, u') (paper), alpha(L) (elastica)
        psi = x[1] + model.tip_slope(x)
        normal = np.array([-np.sin(psi), np.cos(psi)])
        ours = model.tip_acceleration(x, torque(t))
        worst = max(worst, abs(ours - acc @ normal))
        peak = max(peak, abs(ours))
    assert peak > 50.0  # not vacuous: a fast motion
    assert worst < 2e-5 * peak


def _dc_gains(sys, model):
    """Steady response to a unit constant torque: the outputs that do not see the rigid
    motion (tip deflection, strain, tip acceleration) and the joint's acceleration.

    In the coordinates (delta, theta_J, q, and rates) theta_J and dtheta_J drive nothing
    (no damping to ground), so they are dropped and the rest is solved statically."""
    ns, nd = model.layout.size, model.n_modes + 2
    A, B, C = (np.asarray(v) for v in (sys.A, sys.B, sys.C))
    T = np.eye(ns)        # x = T z: theta_M = N (delta + theta_J)
    T[0, 0] = T[0, 1] = T[nd, nd] = T[nd, nd + 1] = N
    Ti = np.linalg.inv(T)
    Az, Bz, Cz = Ti @ A @ T, Ti @ B, C @ T
    keep = [i for i in range(ns) if i not in (1, nd + 1)]
    assert np.abs(Az[np.ix_(keep + [nd + 1], [1, nd + 1])]).max() <= 1e-12 * np.abs(Az).max()
    z = -np.linalg.solve(Az[np.ix_(keep, keep)], Bz[keep])
    return (Cz[:, keep] @ z)[:, 0], float(Az[nd + 1, keep] @ z[:, 0] + Bz[nd + 1, 0])


@pytest.mark.parametrize("nl", ["stiffened", "linear"])
def test_dc_gains_against_the_rigid_body_limit(nl):
    """A constant motor torque tau accelerates the whole arm at alpha = N tau / M_s (hand
    value 414.79 rad/s^2 per N m) and the beam takes the static shape of a cantilever
    loaded by its own inertia, -rho A alpha x per length and -m_p L alpha at the tip:
    u(L) = -alpha (11 rho A L^5 / (120 EI) + m_p L^4 / (3 EI)), root strain
    (h/2) u''(0) = -(h/2) alpha (rho A L^3/3 + m_p L^2) / EI (Euler-Bernoulli).  The tip
    accelerometer then reads L alpha exactly, at any n.  The modal model converges to
    the beam: tip deflection 7.5e-6 relative at n = 2 and 7e-10 at n = 8, root strain
    (a curvature, slower) 1.8e-3 and 2.4e-5 (measured; asserted with a factor 3)."""
    alpha = N / M_S
    u_hand = -alpha * (11 * RHO_A * L**5 / (120 * EI) + MP * L**4 / (3 * EI))
    eps_hand = -alpha * (RHO_A * L**3 / 3 + MP * L**2) / EI * P.thickness / 2
    assert alpha == pytest.approx(414.79, rel=1e-4)
    for n, tol_u, tol_e in ((2, 2.5e-5, 6e-3), (8, 3e-9, 8e-5)):
        model = fa.ArmModel(P, n, nl)
        g, acc_j = _dc_gains(model.statespace(), model)
        assert acc_j == pytest.approx(alpha, rel=1e-11)
        assert g[4] == pytest.approx(L * alpha, rel=1e-11)
        assert g[2] == pytest.approx(u_hand, rel=tol_u)
        assert g[3] == pytest.approx(eps_hand, rel=tol_e)


def test_zeros_of_the_collocated_and_the_hub_channels():
    """tau_M -> theta_M: the motor held still leaves the chain with the motor locked, so
    its zeros are +-j times those frequencies.  tau_M -> theta_J: the hub held still leaves
    the clamped-mass beam, so its zeros are +-j omega_i of the assumed modes (Table I:
    beta_1 L = 1.27960, omega_1 = 19.786 rad/s, by the frequency equation)."""
    model = fa.ArmModel(P, 3)
    sys = model.statespace()
    zm = np.sort(np.abs(sys[0, 0].zeros()))
    zj = np.sort(np.abs(sys[1, 0].zeros()))
    locked = model.chain_frequencies(motor_locked=True)
    np.testing.assert_allclose(zm, np.repeat(locked, 2), rtol=1e-8)
    np.testing.assert_allclose(zj, np.repeat(model.modes.omega, 2), rtol=1e-8)
    assert model.modes.omega[0] == pytest.approx(19.786, rel=1e-4)
    assert np.all(np.abs(sys[1, 0].zeros().real) < 1e-6 * zj.max())


def test_sampled_statespace_is_the_zero_order_hold():
    model = fa.ArmModel(P, 2)
    Ts = 1e-3
    sysd = model.statespace(sample_time=Ts)
    A, B = model.linearize()
    ns = A.shape[0]
    big = np.zeros((ns + 1, ns + 1))
    big[:ns, :ns], big[:ns, ns:] = A * Ts, B * Ts
    E = scipy.linalg.expm(big)
    assert sysd.dt == Ts
    np.testing.assert_allclose(sysd.A, E[:ns, :ns], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(sysd.B, E[:ns, ns:], rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(sysd.C, model.statespace().C)
    assert sysd.output_labels == list(OUTPUTS)


def test_outputs_by_name_and_a_gauge_away_from_the_root():
    model = fa.ArmModel(P, 2)
    sys = model.statespace(outputs=("theta_J", "root_strain", "dq_1"), strain_position=0.1)
    assert sys.output_labels == ["theta_J", "root_strain", "dq_1"]
    x = np.random.default_rng(1).normal(size=model.layout.size) * 1e-3
    y = np.asarray(sys.C) @ x
    assert y[1] == pytest.approx(model.surface_strain(x, 0.1), rel=1e-13)
    assert y[1] != pytest.approx(model.root_strain(x), rel=1e-3)
    assert y[2] == x[model.layout.dq][0]
    with pytest.raises(fa.ConfigError, match="output 'tip_speed' is not known"):
        model.statespace(outputs=("tip_speed",))


def test_modes_bode_and_the_zeros_in_json(tmp_path, capsys):
    """`flexarm modes --bode FILE` draws the responses; --json lists each channel's zeros:
    the motor and hub channels only on the imaginary axis (minimum phase, interlacing the
    poles), the tip accelerometer a mirrored real pair (non-minimum phase)."""
    import json

    from PIL import Image

    from flexarm.cli import main

    png = tmp_path / "bode.png"
    assert main(["modes", "--json", "--bode", str(png)]) == 0
    data = json.loads(capsys.readouterr().out)
    zeros = {k: np.array([complex(*z) for z in v]) for k, v in data["zeros_rad_s"].items()}
    assert set(zeros) == set(OUTPUTS)
    for name in ("theta_M", "theta_J"):
        assert np.all(zeros[name].real == 0)
    np.testing.assert_allclose(np.sort(np.abs(zeros["theta_M"]))[::2],
                               data["chain_motor_locked"]["omega_rad_s"], rtol=1e-8)
    real = zeros["tip_acceleration"][zeros["tip_acceleration"].imag == 0]
    assert np.any(real.real > 100) and np.any(real.real < -100)
    with Image.open(png) as im:
        assert im.size[0] > 800 and im.size[1] > 800
    assert main(["modes", "--bode", str(png)]) == 0
    out = capsys.readouterr().out
    assert "(NMP)" in out and "frequency responses written to" in out
