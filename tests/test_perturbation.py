"""Singular perturbation split (paper section III, docs/paper-notes.md).

Scales, slow model, quasi-steady deflections, the corrected and literal fast subsystems,
their scaling, controllability, and the LQR of the fast subsystem.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from flexarm import (
    PAPER_FAST_GAIN,
    ArmModel,
    DesignError,
    FastFeedback,
    SingularPerturbation,
    controllable,
)
from flexarm.control import perturbation as pert


@pytest.fixture(scope="module")
def table1_n1():
    return ArmModel(n_modes=1)


@pytest.fixture(scope="module")
def table1_n2():
    return ArmModel(n_modes=2)


# --- scales -------------------------------------------------------------------------------
def test_scales_table_i(table1_n2):
    """k_c = min(K, omega_i^2) is the first link mode, omega_1^2 = 391.5 (NOTES 4)."""
    sp = SingularPerturbation(table1_n2)
    m = table1_n2
    assert sp.k_c == min(m.params.gear_stiffness, *m.omega2)
    assert sp.k_c == m.omega2[0]
    # NOTES quotes 4 significant digits: 0.1 % covers the rounding of the quoted value
    assert sp.k_c == pytest.approx(391.5, rel=1e-3)
    assert sp.mu == pytest.approx(2.554e-3, rel=1e-3)
    assert sp.epsilon == pytest.approx(0.0505, rel=1e-3)
    # definitions hold exactly
    assert sp.mu == pytest.approx(1.0 / sp.k_c, rel=1e-15)
    assert sp.epsilon == pytest.approx(np.sqrt(sp.mu), rel=1e-15)


def test_h11_at_rest_one_mode(table1_n1):
    """H = M_0^-1 of the link block at q = 0; H_11 = 525.9 for one mode (NOTES 4)."""
    m = table1_n1
    sp = SingularPerturbation(m)
    # independent build of the link block from the full mass matrix
    M_link = m.mass_matrix(m.rest_state())[1:, 1:]
    np.testing.assert_allclose(sp.H, np.linalg.inv(M_link), rtol=1e-12)
    assert sp.H[0, 0] == pytest.approx(525.9, rel=1e-4)  # 4 digits quoted
    # Schur complement form 1 / (I_0 - h.h)
    assert sp.H[0, 0] == pytest.approx(1.0 / (m.I0 - m.h @ m.h), rel=1e-12)


def test_slow_inertia(table1_n2):
    """M_11(0) + N^2 J_M = 0.1351 + 0.106 (NOTES 4)."""
    m = table1_n2
    sp = SingularPerturbation(m)
    p = m.params
    assert m.I0 == pytest.approx(0.1351, rel=1e-3)  # 4 digits quoted
    assert p.gear_ratio**2 * p.motor_inertia == pytest.approx(0.106, rel=1e-12)
    assert sp.slow_inertia == pytest.approx(m.I0 + 0.106, rel=1e-12)
    A, B = sp.slow_matrices()
    np.testing.assert_array_equal(A, [[0.0, 1.0], [0.0, 0.0]])
    assert B[1, 0] == pytest.approx(p.gear_ratio / sp.slow_inertia, rel=1e-15)
    assert sp.slow_acceleration(0.03) == pytest.approx(100 * 0.03 / (m.I0 + 0.106), rel=1e-14)


# --- quasi-steady values --------------------------------------------------------------------
@pytest.mark.parametrize("n_modes", [1, 2, 3])
@pytest.mark.parametrize("tau", [0.05, -0.013])
def test_quasi_steady_is_the_accelerating_equilibrium(n_modes, tau):
    """Constant tau on the linear model: the steady-acceleration solution of the full
    equations (ddq = 0, ddelta = 0, so ddtheta_M = N a and ddtheta_J = a) is exactly
    (a, delta_bar, q_bar) of eqs. 15-16 and 22 (the slow model is exact for this motion)."""
    m = ArmModel(n_modes=n_modes, nonlinearity="linear")
    sp = SingularPerturbation(m)
    p = m.params
    n, N = m.n_modes, p.gear_ratio
    M = m.mass_matrix(m.rest_state())
    Kst = m.stiffness_matrix()
    # unknowns z = (a, delta, q_1..q_n); coordinates theta_J = 0, theta_M = N delta
    # M @ [N a, a, 0] + Kst @ [N delta, 0, q] = [tau, 0, 0]
    G = np.zeros((n + 2, n + 2))
    G[:, 0] = M @ np.concatenate([[N, 1.0], np.zeros(n)])
    G[:, 1] = Kst @ np.concatenate([[N, 0.0], np.zeros(n)])
    G[:, 2:] = Kst[:, 2:]
    z = np.linalg.solve(G, np.concatenate([[tau, 0.0], np.zeros(n)]))
    a, delta, q = z[0], z[1], z[2:]

    q_bar, delta_bar = sp.quasi_steady(tau)
    # 1e-10 relative: the two are the same linear algebra done two ways (rounding only)
    assert sp.slow_acceleration(tau) == pytest.approx(a, rel=1e-10)
    assert delta_bar == pytest.approx(delta, rel=1e-10)
    np.testing.assert_allclose(q_bar, q, rtol=1e-10, atol=1e-10 * np.abs(q).max())
    # closed forms: q_bar = -h a / omega^2, delta_bar = (N tau - N^2 J_M a) / K
    np.testing.assert_allclose(q_bar, -m.h * a / m.omega2, rtol=1e-10)
    assert delta_bar == pytest.approx((N * tau - N**2 * p.motor_inertia * a)
                                      / p.gear_stiffness, rel=1e-12)
    np.testing.assert_allclose(q_bar, sp.quasi_steady_coefficients * a, rtol=1e-10)

    # and it is a solution of the plant's own right-hand side: constant accelerations
    x = m.rest_state()
    x[0] = N * delta_bar
    x[2:2 + n] = q_bar
    acc = m.accelerations(x, tau)
    np.testing.assert_allclose(acc[:2], [N * a, a], rtol=1e-10)
    np.testing.assert_allclose(acc[2:], 0.0, atol=1e-10 * abs(a))


def test_quasi_steady_paper_formula_form(table1_n2):
    """Eq. 16 form q_bar = Omega^-2 H22^-1 H21 (N tau - N^2 J_M a) equals -h a / omega^2."""
    m = table1_n2
    sp = SingularPerturbation(m)
    p = m.params
    H = np.linalg.inv(m.mass_matrix(m.rest_state())[1:, 1:])
    tau, acc = 0.02, 3.7  # an arbitrary (not slow-model) acceleration
    jt = p.gear_ratio * tau - p.gear_ratio**2 * p.motor_inertia * acc
    q_paper = np.linalg.solve(H[1:, 1:], H[1:, 0]) * jt / m.omega2
    q_bar, delta_bar = sp.quasi_steady(tau, ddtheta_bar=acc)
    np.testing.assert_allclose(q_bar, q_paper, rtol=1e-12)
    assert delta_bar == pytest.approx(jt / p.gear_stiffness, rel=1e-14)
    # with the slow acceleration the joint torque equals I_0 a, so eq. 16 is -h a/omega^2
    a = sp.slow_acceleration(tau)
    q_bar, _ = sp.quasi_steady(tau)
    np.testing.assert_allclose(q_bar, -m.h / m.omega2 * a, rtol=1e-12)


# --- fast subsystem against the full linearised plant ---------------------------------------
def _fast_rows_of_full_plant(m: ArmModel):
    """Full linear plant at rest, in (theta_J, q, delta, rates) coordinates, restricted to
    the fast states (q, dq, delta, ddelta) in the fast-subsystem order; also returns the
    columns of theta_J and dtheta_J in the fast rows (coupling to the rigid mode)."""
    n = m.n_modes
    N = m.params.gear_ratio
    A, B = m.linearize(m.rest_state())  # complex step: exact to rounding
    nd = n + 2
    # P: (theta_M, theta_J, q) -> (theta_J, q, delta), delta = theta_M / N - theta_J
    P = np.zeros((nd, nd))
    P[0, 1] = 1.0
    P[1:1 + n, 2:] = np.eye(n)
    P[1 + n, 0] = 1.0 / N
    P[1 + n, 1] = -1.0
    T = scipy.linalg.block_diag(P, P)
    Az = T @ A @ np.linalg.inv(T)
    Bz = T @ B
    q = list(range(1, 1 + n))
    fast = q + [nd + i for i in q] + [1 + n, nd + 1 + n]  # (q, dq, delta, ddelta)
    rigid = [0, nd]  # theta_J, dtheta_J
    return Az[np.ix_(fast, fast)], Bz[fast], Az[np.ix_(fast, rigid)]


@pytest.mark.parametrize("n_modes", [1, 2, 3])
def test_corrected_fast_model_is_the_linearised_plant(n_modes):
    """At rest the linear plant's (q, delta) dynamics decouple from the rigid mode
    (theta_J is cyclic), so the corrected fast model equals those rows exactly."""
    m = ArmModel(n_modes=n_modes, nonlinearity="linear")
    sp = SingularPerturbation(m)
    Af, Bf = sp.fast_subsystem("corrected", "physical")
    A_fast, B_fast, A_rigid = _fast_rows_of_full_plant(m)
    scale = np.abs(Af).max()
    # rounding only (complex step is exact; the transform adds ~1e-16 relative)
    np.testing.assert_allclose(Af, A_fast, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(Bf, B_fast, rtol=1e-12)
    np.testing.assert_allclose(A_rigid, 0.0, atol=1e-12 * scale)


def test_corrected_fast_model_with_damping():
    """Modal and gear damping enter the corrected fast model as in the full plant."""
    params = ArmModel().params.replace(modal_damping=(0.01, 0.02), joint_damping=0.3)
    m = ArmModel(params, n_modes=2, nonlinearity="linear")
    Af, Bf = SingularPerturbation(m).fast_subsystem("corrected", "physical")
    A_fast, B_fast, A_rigid = _fast_rows_of_full_plant(m)
    scale = np.abs(Af).max()
    np.testing.assert_allclose(Af, A_fast, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(Bf, B_fast, rtol=1e-12)
    np.testing.assert_allclose(A_rigid, 0.0, atol=1e-12 * scale)


@pytest.mark.parametrize("n_modes", [1, 2])
def test_paper_form_drops_exactly_h11_and_h12(n_modes):
    """Eq. 24 as printed lacks +H12 Omega^2 (q columns) and -H11 K (delta column) in the
    deflection row; everything else is the same (undamped Table I)."""
    m = ArmModel(n_modes=n_modes)
    sp = SingularPerturbation(m)
    n = m.n_modes
    Ac, Bc = sp.fast_subsystem("corrected", "physical")
    Ap, Bp = sp.fast_subsystem("paper", "physical")
    H = sp.H
    D = Ac - Ap
    expected = np.zeros_like(D)
    expected[2 * n + 1, :n] = H[0, 1:] * m.omega2
    expected[2 * n + 1, 2 * n] = -H[0, 0] * m.params.gear_stiffness
    np.testing.assert_allclose(D, expected, rtol=1e-13, atol=1e-13 * np.abs(Ac).max())
    np.testing.assert_array_equal(Bc, Bp)
    assert np.all(expected[2 * n + 1, :n] != 0.0)
    if n_modes == 1:  # NOTES: the dropped H11 is 56 times the kept 1/(N^2 J_M)
        kept = 1.0 / (m.params.gear_ratio**2 * m.params.motor_inertia)
        assert H[0, 0] / kept == pytest.approx(55.7, rel=1e-2)


@pytest.mark.parametrize("n_modes", [1, 2, 4])
def test_fast_eigenvalues_are_chain_frequencies(n_modes):
    """The corrected fast model is the free chain minus its rigid-body mode."""
    m = ArmModel(n_modes=n_modes)
    sp = SingularPerturbation(m)
    w = m.chain_frequencies()
    lam = np.linalg.eigvals(sp.fast_subsystem("corrected", "physical")[0])
    mags = np.sort(np.abs(lam))[::2]  # conjugate pairs
    np.testing.assert_allclose(mags, w, rtol=1e-8)
    np.testing.assert_allclose(lam.real, 0.0, atol=1e-8 * w.max())  # undamped
    lam_s = np.linalg.eigvals(sp.fast_subsystem("corrected", "scaled")[0])
    np.testing.assert_allclose(np.sort(np.abs(lam_s))[::2], sp.epsilon * w, rtol=1e-8)


@pytest.mark.parametrize("form", ["corrected", "paper"])
def test_scaled_and_physical_forms(table1_n2, form):
    """A_f = eps S A S^-1, B_f = eps S B (x_f = S x_phys, fast time t / eps)."""
    sp = SingularPerturbation(table1_n2)
    A, B = sp.fast_subsystem(form, "physical")
    Af, Bf = sp.fast_subsystem(form, "scaled")
    S = np.diag(sp.scaling())
    eps = sp.epsilon
    np.testing.assert_allclose(Af, eps * S @ A @ np.linalg.inv(S), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(Bf, eps * S @ B, rtol=1e-14)
    n = table1_n2.n_modes
    kc = sp.k_c
    np.testing.assert_allclose(sp.scaling(), [kc] * n + [eps * kc] * n + [kc, eps * kc],
                               rtol=1e-15)
    K = np.arange(1.0, 2 * n + 3)
    np.testing.assert_allclose(sp.physical_gain(K), K * sp.scaling(), rtol=1e-15)


def test_fast_subsystem_bad_options(table1_n1):
    sp = SingularPerturbation(table1_n1)
    with pytest.raises(DesignError, match="fast.form"):
        sp.fast_subsystem("literal")
    with pytest.raises(DesignError, match="fast.coordinates"):
        sp.fast_subsystem("corrected", "si")


# --- controllability ----------------------------------------------------------------------
@pytest.mark.parametrize("form", ["corrected", "paper"])
def test_table_i_fast_pair_controllable(table1_n2, form):
    sp = SingularPerturbation(table1_n2)
    A, B = sp.fast_subsystem(form)
    assert controllable(A, B)
    sp.check_controllable(form)  # does not raise
    # cross-check with the Kalman rank on the (well conditioned) scaled one-mode pair
    A1, B1 = SingularPerturbation(ArmModel(n_modes=1)).fast_subsystem(form)
    C = np.hstack([np.linalg.matrix_power(A1, k) @ B1 for k in range(4)])
    assert np.linalg.matrix_rank(C) == 4


def test_uncontrollable_pairs():
    # a mode the input does not reach
    A = np.diag([-1.0, -2.0, -3.0])
    B = np.array([[1.0], [1.0], [0.0]])
    assert not controllable(A, B)
    # repeated eigenvalue with one input: never controllable
    assert not controllable(np.eye(2), np.array([[1.0], [1.0]]))
    # an oscillator with the force on one of two identical uncoupled copies
    A2 = np.zeros((4, 4))
    A2[0, 1] = A2[2, 3] = 1.0
    A2[1, 0] = A2[3, 2] = -4.0
    assert not controllable(A2, np.array([[0.0], [1.0], [0.0], [0.0]]))
    A2[1, 2] = A2[3, 0] = 0.5  # coupled: now controllable
    assert controllable(A2, np.array([[0.0], [1.0], [0.0], [0.0]]))


def test_check_controllable_raises(table1_n1, monkeypatch):
    """An uncontrollable fast subsystem cannot give a fast feedback: DesignError."""
    def decoupled(self, form="corrected", coordinates="scaled"):
        A = np.zeros((4, 4))
        A[0, 1] = A[2, 3] = 1.0
        A[1, 0] = -2.0
        A[3, 2] = -5.0
        B = np.array([[0.0], [0.0], [0.0], [1.0]])  # the link mode is not reached
        return A, B

    monkeypatch.setattr(pert.SingularPerturbation, "fast_subsystem", decoupled)
    sp = SingularPerturbation(table1_n1)
    with pytest.raises(DesignError, match="not controllable"):
        sp.check_controllable()
    with pytest.raises(DesignError, match="not controllable"):
        FastFeedback.lqr(table1_n1)


# --- LQR ----------------------------------------------------------------------------------
def test_lqr_solves_the_riccati_equation(table1_n1):
    sp = SingularPerturbation(table1_n1)
    ff = FastFeedback.lqr(table1_n1, Q=(100, 10, 10, 10), R=100)
    A, B = sp.fast_subsystem("corrected", "scaled")
    Q = np.diag([100.0, 10.0, 10.0, 10.0])
    R = np.array([[100.0]])
    P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    K = np.linalg.solve(R, B.T @ P).ravel()
    np.testing.assert_allclose(ff.gain_scaled, K, rtol=1e-8)
    # the Riccati residual of the returned gain's P (reconstructed) is ~0
    res = A.T @ P + P @ A - P @ B @ np.linalg.solve(R, B.T @ P) + Q
    assert np.abs(res).max() < 1e-8 * np.abs(P).max()
    eig = ff.closed_loop_eigenvalues()
    assert np.all(eig.real < 0)
    np.testing.assert_allclose(np.sort_complex(eig),
                               np.sort_complex(np.linalg.eigvals(A - B @ K[None, :])),
                               rtol=1e-8)
    # the physical gain gives the same closed loop in physical coordinates (time / eps)
    eig_p = ff.closed_loop_eigenvalues(coordinates="physical")
    np.testing.assert_allclose(np.sort_complex(eig_p), np.sort_complex(eig / sp.epsilon),
                               rtol=1e-8)
    # NOTES 4: the printed K_opt is not reproduced; the computed gain differs from it
    assert not np.allclose(ff.gain_scaled, PAPER_FAST_GAIN, rtol=0.1)


def test_lqr_per_state_weights_two_modes(table1_n2):
    """Per-kind weights (4 values) expand to 2n+2; the gain stabilises the fast model."""
    ff4 = FastFeedback.lqr(table1_n2, Q=(100, 10, 10, 10), R=100)
    ff6 = FastFeedback.lqr(table1_n2, Q=(100, 100, 10, 10, 10, 10), R=100)
    np.testing.assert_allclose(ff4.gain_scaled, ff6.gain_scaled, rtol=1e-10)
    assert ff4.gain_scaled.size == 6
    assert np.all(ff4.closed_loop_eigenvalues().real < 0)


@pytest.mark.parametrize("n_modes", [1, 2])
def test_paper_gain_stabilises_corrected_fast_model(n_modes):
    m = ArmModel(n_modes=n_modes)
    ff = FastFeedback.from_gain(m, "paper")
    if n_modes == 2:  # padded: the second mode's states are not fed back
        np.testing.assert_array_equal(ff.gain_scaled, [-0.7089, 0.0, -0.418, 0.0,
                                                       6.3735, 0.3369])
    else:
        np.testing.assert_array_equal(ff.gain_scaled, PAPER_FAST_GAIN)
    eig = ff.closed_loop_eigenvalues("corrected")
    assert np.all(eig.real < 0), eig
    A, B = SingularPerturbation(m).fast_subsystem("corrected")
    assert np.abs(np.linalg.eigvals(A)).min() > 0  # open loop: undamped, marginal
    assert np.all(np.abs(np.linalg.eigvals(A).real) < 1e-9)


def test_fast_subsystem_controllable_at_many_modes():
    # badly scaled at high n (entries up to 7e6, eigenvalues below 1e3): the PBH test
    # balances A first; an uncontrollable pair is still refused (test above)
    for n in (6, 12):
        m = ArmModel(n_modes=n)
        SingularPerturbation(m).check_controllable("corrected")
        fast = FastFeedback.dlqr(m, 1e-3, (100.0, 10.0, 10.0, 10.0), 1e4)
        assert np.all(np.isfinite(fast.gain_physical))
