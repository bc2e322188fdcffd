"""The "elastica" link (the beam in its tangent angle; ``docs/elastica.md``).

Its compiled RHS against the readable reference, its linearisation at rest (the "linear"
model's) and about a steady spin (the stiffened models'), the mass matrix, the node rule,
energy conservation and the power balance, the kinetic energy by brute force, the static
large deflection against the elastica of solve_bvp, a sympy re-derivation of Lagrange's
equations from the inertial positions, and the outputs.  The oracle of
``tests/geometric_beam.py`` is itself a tangent-angle elastica, so it is not an
independent check of this model's formulation: the static elastica, the brute-force
kinetic energy and the sympy derivation are.  The accuracy against the oracle is in
``tests/test_fidelity.py``, the integrators in ``tests/test_integrator.py``.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
import sympy as sp
from numba import njit
from scipy.integrate import simpson, solve_ivp
from scipy.optimize import minimize

import flexarm as fa
from flexarm.arm import ElasticaLink, Link
from flexarm.arm import kernel as pk
from flexarm.arm.quadrature import elastica_nodes
from lagrange_util import lagrange_equations, numeric_accelerations

P = fa.TABLE_I
# every optional effect on: damping, tip rotary inertia
DAMPED = P.replace(modal_damping=0.01, joint_damping=0.05, motor_damping=1e-4,
                   tip_inertia=2e-4)


@functools.lru_cache(maxsize=32)
def arm(n, params=P):
    return fa.ArmModel(params, n, "elastica")


def link_with_nodes(n, nq, params=P):
    """An elastica link of n modes on nq nodes (not the default rule)."""
    m = arm(n, params)
    return ElasticaLink(m.modes, params, m.C, nq=nq)


def state(m, rng, tip=0.35, rate=12.0, mode_rate=3.0):
    """Random state with |u_tip| up to ``tip`` (m) along mode 1, small higher modes, the
    hub up to ``rate`` rad/s and the gear twisted by up to 2 mrad."""
    n = m.n_modes
    x = m.rest_state()
    x[1] = rng.uniform(-3, 3)
    x[0] = m.params.gear_ratio * (x[1] + rng.uniform(-2e-3, 2e-3))
    x[2] = rng.uniform(-1, 1) * tip / m.modes.tip[0]
    x[3:2 + n] = rng.uniform(-1, 1, n - 1) * 0.01 / np.arange(2, n + 1) ** 2
    x[n + 3] = rng.uniform(-rate, rate)
    x[n + 2] = m.params.gear_ratio * (x[n + 3] + rng.uniform(-0.1, 0.1))
    x[n + 4:] = rng.uniform(-1, 1, n) * mode_rate
    return x


def test_kernel_kinds_are_the_links():
    """The links' kernel_kind codes are the kernel's KIND_* (link.py holds no numba)."""
    assert fa.ArmModel(P, 2, "elastica").link.kernel_kind == pk.KIND_ELASTICA
    assert fa.ArmModel(P, 2, "stiffened").link.kernel_kind == pk.KIND_STIFFENED
    for nl in ("stiffened_second_order", "paper", "linear"):
        assert fa.ArmModel(P, 2, nl).link.kernel_kind == pk.KIND_QUADRATIC == Link.kernel_kind


# --- kernel vs reference ------------------------------------------------------------------
# n = 3, 4 and 6 are ~20 s each on Table I (the reference's quadrature): make test-long
@pytest.mark.parametrize("n", [1, 2, pytest.param(3, marks=pytest.mark.long),
                               pytest.param(4, marks=pytest.mark.long),
                               pytest.param(6, marks=pytest.mark.long)])
@pytest.mark.parametrize("params", [P, DAMPED], ids=["table1", "damped"])
def test_kernel_matches_reference(n, params):
    """Compiled RHS == ArmModel.rhs at random states up to 0.35 m (half of L) of tip
    deflection and 12 rad/s: accelerations to 1e-11 of their largest entry (measured
    <= 5.6e-12: the kernel solves by Cholesky of the rows of Z = R X, the reference by LU
    of X^T W X, and cond(M) ~ I_0 / (the residual hub inertia) = 1e3..3e3).  The rates are
    copied exactly."""
    m = arm(n, params)
    plant = fa.FlexiblePlant(m)
    rng = np.random.default_rng(n)
    nd = n + 2
    for _ in range(40):
        x = state(m, rng, tip=0.35)
        out = plant.rhs(0.0, x, 0.1)
        ref = m.rhs(0.0, x, 0.1)
        np.testing.assert_array_equal(out[:nd], ref[:nd])
        assert np.abs(out - ref)[nd:].max() <= 1e-11 * np.abs(ref[nd + 1:]).max()


def test_sincos_matches_numpy():
    """The kernel's branch-free sincos: within 5e-16 of numpy on [-20, 20] rad (4e5
    points); the tangent angles of the beam are a few rad at most."""

    @njit
    def both(a):
        out = np.empty((2, a.size))
        for i in range(a.size):
            out[0, i], out[1, i] = pk.sincos(a[i])
        return out

    a = np.linspace(-20.0, 20.0, 400001)
    out = both(a)
    assert np.abs(out[0] - np.cos(a)).max() < 5e-16
    assert np.abs(out[1] - np.sin(a)).max() < 5e-16


# --- linearisation, frequencies, mass matrix ----------------------------------------------
@pytest.mark.parametrize("n", [1, 2, 3, 4, 6])
@pytest.mark.parametrize("params", [P, DAMPED], ids=["table1", "damped"])
def test_linearisation_at_rest_is_the_linear_model(n, params):
    """Issue 13: (A, B) about rest equal the "linear" model's to rounding, payload and its
    rotary inertia and damping on.  By construction: M(0) = M_lin exactly for any node
    rule, V quadratic, the velocity forces quadratic in the rates.  Measured <= 1.5e-13 of
    max |A| (the solve), B identical; the chain frequencies to 1e-10."""
    m = arm(n, params)
    lin = fa.ArmModel(params, n, "linear")
    A, B = m.linearize()
    Al, Bl = lin.linearize()
    assert np.abs(A - Al).max() <= 1e-12 * np.abs(Al).max()
    assert np.abs(B - Bl).max() <= 1e-14 * np.abs(Bl).max()
    np.testing.assert_allclose(m.chain_frequencies(), lin.chain_frequencies(), rtol=1e-10)
    M0, Ml = m.mass_matrix(m.rest_state()), lin.mass_matrix(lin.rest_state())
    assert np.abs(M0 - Ml).max() <= 1e-14 * np.abs(Ml).max()


@pytest.mark.parametrize("n", [2, 4])
def test_spin_linearisation_is_the_geometric_stiffness(n):
    """The second-order coefficient of M_11(q) on the nodes is M_u - G (the stiffened
    models' C): the exact kinematics linearised about a steady spin gives Southwell's
    geometric stiffness, so ArmModel.C and chain_frequencies(hub_speed) hold.  Measured
    2e-15 relative (asserted 1e-9)."""
    m = arm(n)
    C = fa.ArmModel(P, n, "stiffened").C
    np.testing.assert_allclose(m.link.spin_matrix(), C, rtol=1e-9,
                               atol=1e-12 * np.abs(C).max())
    np.testing.assert_array_equal(m.C, C)


@pytest.mark.parametrize("n", [2, 4, 6])
def test_mass_matrix_positive_definite_at_any_deflection(n):
    """M(q) is a Gram matrix of the velocity field: its link block is SPD with mode-1
    amplitudes up to 1.3 L of (linear) tip deflection, tip slopes to 110 degrees, and
    exactly symmetric.  Its smallest eigenvalue stays above J_J (the hub's own inertia,
    which no deformation removes; measured 4.4e-5 to 5.4e-4 kg m^2 against 4.2e-5)."""
    m = arm(n)
    rng = np.random.default_rng(7)
    slopes = []
    for _ in range(30):
        x = state(m, rng, tip=1.3 * m.params.length)
        M = m.mass_matrix(x)
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M[1:, 1:]).min() > m.params.joint_inertia
        slopes.append(abs(float(m.tip_slope(x))))
    assert max(slopes) > np.pi / 2


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6, 8])
def test_default_quadrature_converged(n):
    """The node rule nq = 4 + 4n: M and the velocity forces within 1e-10 of their
    largest entry of an 80-node rule at 30 % of L of tip deflection and random rates
    (measured <= 8e-11, at n = 8; 4 + 3n misses by 3e-9 to 2e-7)."""
    m = arm(n)
    fine = link_with_nodes(n, 80)
    assert m.link.quadrature.size == elastica_nodes(n) == 4 + 4 * n
    rng = np.random.default_rng(11)
    for _ in range(5):
        x = state(m, rng, tip=0.3 * P.length)
        x[2] = np.sign(x[2]) * 0.3 * P.length / m.modes.tip[0]
        q, dth, dq = x[2:2 + n], x[n + 3], x[n + 4:]
        Mf, cf = fine.terms(q, dth, dq)
        M, c = m.link.terms(q, dth, dq)
        assert np.abs(M - Mf).max() <= 1e-10 * np.abs(Mf).max()
        assert np.abs(c - cf).max() <= 1e-10 * np.abs(cf).max()


# --- energy -------------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.long
def test_energy_conserved_over_10_s():
    """Undamped, unforced, from 20 cm of tip deflection with the hub at 12 rad/s and the
    gear twisted by 2 mrad: T + V constant to 1e-9 relative over 10 s (DOP853 rtol 1e-11
    on the compiled RHS; measured 4.7e-11) while 2 J move in and out of bending."""
    m = arm(2)
    arrays = fa.FlexiblePlant(m).arrays()
    x0 = m.rest_state()
    x0[2] = 0.2 / m.modes.tip[0]
    x0[0] = 2e-3 * m.params.gear_ratio
    x0[5] = 12.0
    x0[4] = 12.0 * m.params.gear_ratio
    dp = np.zeros(5)

    def f(t, x):
        out = np.empty(x.size)
        pk.rhs(t, x, 0.0, *arrays, dp, 0, out)
        return out

    sol = solve_ivp(f, (0.0, 10.0), x0, method="DOP853", rtol=1e-11, atol=1e-12,
                    t_eval=np.linspace(0.0, 10.0, 101))
    assert sol.success
    E = np.array([m.energy(x) for x in sol.y.T])
    Vb = np.array([m.bending_energy(x[2:4]) for x in sol.y.T])
    assert np.ptp(Vb) > 0.1
    assert np.ptp(E) < 1e-9 * E[0], np.ptp(E) / E[0]


@pytest.mark.parametrize("n", [1, 2, 4])
def test_power_balance(n):
    """dE/dt along the RHS (the complex step of E in the direction of x') equals the power
    of the torques minus the dissipation, c_J ddelta^2 + c_M dtheta_M^2 + sum 2 zeta omega
    dq^2, at random large-deflection states: to 1e-9 of the largest power term (measured
    2.8e-13).  E is written out here from the link's mass matrix and the quadratic V."""
    m = arm(n, DAMPED)
    rng = np.random.default_rng(3)
    p = m.params
    nd = n + 2
    hs = 1e-30

    def energy_c(xc):
        q, dthm, dthj, dq = xc[2:nd], xc[nd], xc[nd + 1], xc[nd + 2:]
        v = np.concatenate([[dthj], dq])
        T = 0.5 * (p.motor_inertia * dthm**2 + v @ m.link.mass(q) @ v)
        dl = xc[0] / p.gear_ratio - xc[1]
        return T + 0.5 * p.gear_stiffness * dl**2 + 0.5 * m.omega2 @ (q * q)

    for _ in range(10):
        x = state(m, rng)
        tau_M, tau_J = 0.3, -0.05
        f = m.rhs(0.0, x, tau_M, tau_J)
        dE = energy_c(x + 1j * hs * f).imag / hs
        ddl = x[nd] / p.gear_ratio - x[nd + 1]
        dq = x[nd + 2:]
        terms = [tau_M * x[nd], tau_J * x[nd + 1], -p.joint_damping * ddl**2,
                 -p.motor_damping * x[nd]**2, -(m.modal_c * dq) @ dq]
        assert abs(dE - sum(terms)) <= 1e-9 * max(abs(t) for t in terms)
        # and the model's own energy agrees with the one written out here
        assert m.energy(x) == pytest.approx(float(energy_c(x.astype(complex)).real), rel=1e-14)


def test_kinetic_energy_by_brute_force():
    """T at 25 cm of tip deflection with random rates against positions integrated on a
    16,001-point grid (cumulative Simpson) with complex-step velocities: 1e-10 relative
    (measured 9e-16).  Independent of the node rule and of the mass kernel W."""
    m = arm(3, DAMPED)
    rng = np.random.default_rng(5)
    x = state(m, rng)
    x[2] = 0.25 / m.modes.tip[0]
    n, p = m.n_modes, m.params
    q, dg = x[2:2 + n], x[n + 3:]
    s = np.linspace(0.0, p.length, 16001)
    hs = 1e-30
    th = x[1] + 1j * hs * dg[0]
    qc = q + 1j * hs * dg[1:]
    psi = th + qc @ m.modes.shape(s, 1)
    vel = []
    for fn in (np.cos(psi), np.sin(psi)):
        d = fn.imag / hs
        vel.append(np.concatenate([[0.0], np.cumsum((d[:-2:2] + 4 * d[1:-1:2] + d[2::2])
                                                    * (s[2] - s[0]) / 6.0)]))
    v2 = vel[0] ** 2 + vel[1] ** 2
    T = 0.5 * p.rho_a * simpson(v2, x=s[::2]) + 0.5 * p.tip_mass * v2[-1]
    T += 0.5 * p.motor_inertia * x[n + 2] ** 2 + 0.5 * p.joint_inertia * dg[0] ** 2
    T += 0.5 * p.tip_inertia * (dg[0] + m.modes.tip_slope @ dg[1:]) ** 2
    assert abs(T / m.kinetic_energy(x) - 1.0) < 1e-10


@pytest.mark.parametrize("load", [1.0, 3.0])
def test_static_large_deflection_is_the_elastica(load):
    """Hub held, a dead tip load F across the undeformed beam, F L^2/EI = 1 and 3 (tip
    slopes 26 and 56 degrees): the minimum of V - F u_tip over q (n = 6) against the
    elastica by collocation (solve_bvp).  Measured 9e-8 / 3e-7 of L, the Ritz truncation
    of the slope field (2e-5 / 2e-4 at n = 2, 5e-7 / 2e-6 at n = 4); asserted 1e-6 /
    2e-6 of L.  Small-slope theory is off by 10 % / 66 %."""
    from geometric_beam import elastica_tip_load

    m = arm(6)
    L, EI = P.length, P.bending_stiffness
    F = load * EI / L**2
    x = m.rest_state()

    def fun(q):
        x[2:8] = q
        return m.bending_energy(q) - F * float(m.tip_deflection(x))

    res = minimize(fun, np.zeros(6), method="BFGS", options={"gtol": 1e-12})
    x[2:8] = res.x
    xe, ye = elastica_tip_load(L, EI, F)
    tol = {1.0: 1e-6, 3.0: 2e-6}[load] * L
    assert abs(float(m.tip_axial(x)) - xe) < tol
    assert abs(float(m.tip_deflection(x)) - ye) < tol


# --- sympy re-derivation --------------------------------------------------------------------
@functools.lru_cache(maxsize=2)
def _sympy_model(n):
    """Lagrange's equations from the inertial positions of the mass points, by sympy.

    Point k (a Gauss node of the beam, then the tip) is at
    R(theta_J) sum_j S_kj (cos alpha_j, sin alpha_j), alpha_j = sum_i q_i phi_i'(s_j)
    (numbers from the link's own node rule), with its mass; plus J_M, J_J and J_p turning
    with theta_J + alpha(L).  sympy differentiates T and V itself: no absolute-rate-of-turn
    trick, no mass kernel W, no velocity-force formula of the model.
    """
    m = arm(n, DAMPED)
    p = m.params
    Q = sp.symbols(f"thM thJ q1:{n + 1}")
    Qd = sp.symbols(f"dthM dthJ dq1:{n + 1}")
    tauM, tauJ = sp.symbols("tauM tauJ")
    quad = m.link.quadrature
    nq = quad.size
    dphi = quad.slopes
    alpha = [sum(sp.Float(dphi[j, i]) * Q[2 + i] for i in range(n)) for j in range(nq)]
    cj, sj = [sp.cos(a) for a in alpha], [sp.sin(a) for a in alpha]
    rows = list(quad.S) + [quad.w]
    masses = list(p.rho_a * quad.w) + [p.tip_mass]
    th = Q[1]
    T = sp.Rational(1, 2) * p.motor_inertia * Qd[0] ** 2
    T += sp.Rational(1, 2) * p.joint_inertia * Qd[1] ** 2
    tipslope = sum(sp.Float(m.modes.tip_slope[i]) * Qd[2 + i] for i in range(n))
    T += sp.Rational(1, 2) * p.tip_inertia * (Qd[1] + tipslope) ** 2
    for row, mk in zip(rows, masses, strict=True):
        a = sum(sp.Float(row[j]) * cj[j] for j in range(nq))
        b = sum(sp.Float(row[j]) * sj[j] for j in range(nq))
        X = sp.cos(th) * a - sp.sin(th) * b
        Y = sp.sin(th) * a + sp.cos(th) * b
        vx = sum(sp.diff(X, Q[r]) * Qd[r] for r in range(1, n + 2))
        vy = sum(sp.diff(Y, Q[r]) * Qd[r] for r in range(1, n + 2))
        T += sp.Rational(1, 2) * sp.Float(mk) * (vx**2 + vy**2)
    delta = Q[0] / p.gear_ratio - Q[1]
    V = sp.Rational(1, 2) * p.gear_stiffness * delta**2
    V += sum(sp.Rational(1, 2) * sp.Float(m.omega2[i]) * Q[2 + i] ** 2 for i in range(n))
    ddelta = Qd[0] / p.gear_ratio - Qd[1]
    R = sp.Rational(1, 2) * (p.joint_damping * ddelta**2 + p.motor_damping * Qd[0] ** 2
                             + sum(sp.Float(m.modal_c[i]) * Qd[2 + i] ** 2 for i in range(n)))
    force = [tauM, tauJ] + [0] * n
    M, f = lagrange_equations(T, V, R, force, Q, Qd)
    return numeric_accelerations(M, f, (*Q, *Qd, tauM, tauJ), {})


@pytest.mark.slow
@pytest.mark.long          # ~16 s of sympy: make test-long
def test_accelerations_match_sympy_lagrange():
    """ArmModel.accelerations ("elastica", n = 1) vs Lagrange's equations derived by sympy
    from the inertial positions (see _sympy_model), damping, payload inertia and both
    torques on, tip deflections up to 35 cm, hub rates to 12 rad/s: 1e-9 relative to the
    largest acceleration.  The node rule's error on the linear modal constants, which the
    model takes exactly and sympy through the nodes, is ~1e-14 at nq = 4 + 4n; measured
    1.5e-13.  n = 2 gives 2.9e-13 but takes 200 s of sympy (the prototype's
    scratch/measure2.py)."""
    n = 1
    acc = _sympy_model(n)
    m = arm(n, DAMPED)
    rng = np.random.default_rng(n)
    for _ in range(5):
        x = state(m, rng)
        a_ref = m.accelerations(x, 0.2, -0.03)
        a_sym = acc(x, 0.2, -0.03)
        assert np.abs(a_ref - a_sym).max() <= 1e-9 * np.abs(a_ref).max()


# --- outputs --------------------------------------------------------------------------------
def test_outputs_small_motion_are_the_linear_models():
    """For small q the outputs are the linear model's: tip deflection phi(L).q (to
    O(q^3): 1e-9 relative at 10 um), axial L (to O(q^2)); the root strain is exactly the
    linear model's (the curvature alpha' = phi''.q is exact); the normal tip acceleration
    is L ddtheta + phi(L).ddq at zero rates (1e-6 relative)."""
    m, lin = arm(3), fa.ArmModel(P, 3, "linear")
    rng = np.random.default_rng(2)
    x = state(m, rng, tip=1e-5, rate=0.0, mode_rate=0.0)
    x[3:5] *= 1e-6
    x[3 + 3:] = 0.0
    assert abs(m.tip_deflection(x) - lin.tip_deflection(x)) < 1e-9 * abs(lin.tip_deflection(x))
    assert abs(m.tip_axial(x) - P.length) < 1e-9
    assert m.root_strain(x) == lin.root_strain(x)
    acc = lin.accelerations(x, 0.1)
    an = P.length * acc[1] + lin.modes.tip @ acc[2:]
    assert abs(m.tip_acceleration(x, 0.1) - an) < 1e-6 * abs(an)


def test_tip_acceleration_by_differentiating_the_position():
    """The normal tip acceleration against the second time derivative of the inertial
    tip position along a DOP853 trajectory (rtol 1e-13), projected on the beam's normal at
    the tip, at 25 cm of deflection and 12 rad/s.  The derivative: central differences of
    the dense output at dt = 20 and 10 us, Richardson-extrapolated (error O(dt^4); the
    plain difference is off by 6e-5 at 20 us, and by 1e-6 at 2 us from rounding).
    Measured 1.2e-8 relative; asserted 1e-6."""
    m = arm(2)
    x0 = m.rest_state()
    x0[2] = 0.25 / m.modes.tip[0]
    x0[5], x0[4] = 12.0, 12.0 * P.gear_ratio
    x0[6] = 3.0
    sol = solve_ivp(lambda t, x: m.rhs(t, x, 0.05), (0.0, 2e-3), x0, method="DOP853",
                    rtol=1e-13, atol=1e-14, dense_output=True)
    t = 1e-3

    def second_difference(dt):
        pos = [m.tip_position(sol.sol(t + k * dt)) for k in (-1, 0, 1)]
        return (pos[0] - 2 * pos[1] + pos[2]) / dt**2

    a = (4.0 * second_difference(1e-5) - second_difference(2e-5)) / 3.0
    xc = sol.sol(t)
    psi = xc[1] + float(m.tip_slope(xc))
    an_fd = -np.sin(psi) * a[0] + np.cos(psi) * a[1]
    an = m.tip_acceleration(xc, 0.05)
    assert abs(an - an_fd) < 1e-6 * abs(an), (an, an_fd)


def test_compiled_accelerometer_is_the_models():
    """The compiled tip accelerometer (flexarm.arm.kernel.tip_normal_acceleration on the
    elastica's node rule) equals the model's tip_acceleration at large, fast states: to
    1e-11 of the reading (measured 1.5e-12; the RHS kernel's own agreement)."""

    @njit
    def reading(x, dx, ta):
        return pk.tip_normal_acceleration(x, dx, ta)

    m = arm(3)
    plant = fa.FlexiblePlant(m)
    ta = pk.tip_kinematics(m)
    assert ta[1] == pk.TIP_ELASTICA
    rng = np.random.default_rng(9)
    for _ in range(10):
        x = state(m, rng, tip=0.3)
        ours = reading(x, plant.rhs(0.0, x, 0.1), ta)
        ref = m.tip_acceleration(x, 0.1)
        assert abs(ours - ref) <= 1e-11 * max(abs(ref), 1.0)
