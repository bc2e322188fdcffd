"""The geometrically consistent stiffened model ("stiffened", foreshortening kinematics
and fourth-order curvature): compiled kernel vs the numpy reference, convergence of its
mass and bending points, its bending energy against the exact curvature, positive
definiteness at large deflections, agreement with "stiffened_second_order" to second
order, an independent sympy re-derivation from the kinematics and the energies, energy
conservation, and the Campbell behaviour of the linearisation about a steady spin.

The model (``docs/stiffening.md``): a beam point at x is at p = (x - q^T D(x) q / 2,
phi(x).q) in the hub frame, D(x) = int_0^x phi' phi'^T; T is the exact kinetic energy of
hub, beam, payload and payload rotary inertia for that kinematics, and the bending energy
V_b = 1/2 int EI u''^2 (1 + u'^2) dx is that of the exact curvature u'' / sqrt(1 - u'^2)
to the same (fourth) order.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad
from scipy.linalg import eigh

from energy_util import dop853_energy_run
from flexarm import NONLINEARITIES, RK4, TABLE_I, ArmModel, FlexiblePlant, OpenLoop, simulate
from flexarm.arm import kernel as pk
from flexarm.arm.quadrature import (
    bending_points,
    compressed_bending,
    compressed_points,
    foreshortening_points,
    slope_integral,
)
from lagrange_util import lagrange_equations, numeric_accelerations

# every optional effect on: damping, tip rotary inertia
DAMPED = TABLE_I.replace(modal_damping=0.01, joint_damping=0.05, motor_damping=1e-4,
                         tip_inertia=2e-4)
# the soft drive of test_model_physics (hub-gear mode at 230 rad/s: non-stiff, fast runs)
SOFT = TABLE_I.replace(tip_inertia=3e-4, joint_inertia=0.01, gear_stiffness=300.0)


@functools.lru_cache(maxsize=64)
def _model(params, n, nonlinearity="stiffened"):
    return ArmModel(params, n, nonlinearity)


def _state(model, rng, tip=0.15, rate=10.0, mode_rate=3.0):
    """Random state: |u_tip| <= tip (each mode contributing at most tip / n), hub angle and
    rate, gear deflection ~1e-3 rad, modal rates."""
    n = model.n_modes
    lay = model.layout
    N = model.params.gear_ratio
    x = np.zeros(lay.size)
    x[1] = rng.uniform(-3, 3)
    x[lay.q] = rng.uniform(-1, 1, n) * tip / (n * np.abs(model.modes.tip))
    x[0] = N * (x[1] + rng.uniform(-1e-3, 1e-3))
    x[lay.dtheta_J] = rng.uniform(-rate, rate)
    x[lay.dtheta_M] = N * (x[lay.dtheta_J] + rng.uniform(-0.1, 0.1))
    x[lay.dq] = rng.uniform(-1, 1, n) * mode_rate
    return x


# --- compiled kernel vs the numpy reference -------------------------------------------------
@pytest.mark.parametrize("nonlinearity", NONLINEARITIES)
@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_kernel_matches_reference(nonlinearity, n):
    """FlexiblePlant.rhs (numba) == ArmModel.rhs at random states with |u_tip| up to 0.5 L
    and hub rates up to 10 rad/s (second-order model: 2 mm, its range of validity).

    Quadratic models: the same formulas, per-component rtol 1e-12 (measured <= 2e-15).
    'stiffened': the kernel takes the quadratic parts from the modal constants and the
    rest from n(n+1)/2 compressed points, the reference sums J^T J over 25+ Gauss points
    and solves with LU; the two agree to the conditioning of M (cond 1e3 to 1e5: the
    hub's residual inertia I0 - h.h is 2.8e-4 of I0 at n = 2; errors of eps |M| in the
    entries give cond(M) eps in the accelerations, whatever the implementation; against an
    mpmath solve both are off by up to ~1e-12).  Measured over 300 states per n: relative
    error in the kinetic-energy norm sqrt(d^T M d / a^T M a) <= 6e-14 / 4e-13 / 1.1e-12 /
    3e-13 (n = 1..4), per component the same relative to max(|a_i|, the largest link
    acceleration).  Asserted 3e-12 for both.  'elastica' (its mass matrix is nonlinear
    too, solved by Cholesky in the kernel and by LU in the reference) is held to the same
    two norms: measured <= 4.9e-13 and 7.9e-13 (numpy 2.4, numba 0.68), while its plain
    per-component error reaches 1.5e-12 at n = 4, on an acceleration 170x smaller than
    the largest of the same state (an earlier toolchain passed 1e-12 per component).
    """
    model = _model(DAMPED, n, nonlinearity)
    plant = FlexiblePlant(model)
    rng = np.random.default_rng(100 + n)
    nd = n + 2
    tip = 0.002 if nonlinearity == "stiffened_second_order" else 0.5 * DAMPED.length
    for _ in range(40):
        x = _state(model, rng, tip=tip)
        tau = rng.uniform(-0.2, 0.2)
        got = plant.rhs(0.3, x, tau)
        ref = model.rhs(0.3, x, tau)
        np.testing.assert_array_equal(got[:nd], ref[:nd])
        if nonlinearity not in ("stiffened", "elastica"):
            np.testing.assert_allclose(got, ref, rtol=1e-12, atol=0)
            continue
        np.testing.assert_allclose(got[nd], ref[nd], rtol=1e-12, atol=0)  # motor
        d, a = got[nd:] - ref[nd:], ref[nd:]
        M = model.mass_matrix(x)
        assert np.sqrt(d @ M @ d / (a @ M @ a)) < 3e-12
        scale = np.maximum(np.abs(a[1:]), np.abs(a[1:]).max())
        assert np.all(np.abs(d[1:]) <= 3e-12 * scale)


def _bent_state(model, tip, rng):
    """Rest, hub at 0.4 rad, bent by ``tip`` along mode 1 and 5 % of that along the others."""
    n = model.n_modes
    x = model.rest_state(0.4)
    x[2] = tip / model.modes.tip[0]
    x[3:n + 2] = rng.uniform(-1, 1, n - 1) * 0.05 * tip / np.abs(model.modes.tip[1:])
    return x


@pytest.mark.parametrize("n", [1, 2, 3, 4, 6])
def test_kernel_bending_term(n):
    """The quartic curvature force in the compiled kernel (compressed for n <= 3, bending
    points beyond): at states bent by 10-30 cm at the tip with the hub at rest (so that
    only the elastic forces and the mass matrix act), the kernel matches ArmModel.rhs in
    the kinetic-energy norm (measured <= 3.2e-13; asserted 3e-12), while the same kernel
    without V_4 is off by 1e-3 or more (measured 0.02 to 0.5): the term is there, and it
    is the same in both."""
    model = _model(DAMPED, n)
    plant = FlexiblePlant(model)
    arrays = list(plant.arrays())
    pb, pS = arrays[8], arrays[9]
    if n <= 3:
        assert pb.shape == (0, 2 * n + 1) and 0 < pS.shape[0] <= n * (n + 1) // 2
    else:
        assert pb.shape == (model.bending.size, 2 * n + 1) and pS.shape == (0, n, n)
    no_bend = arrays.copy()
    no_bend[8], no_bend[9] = np.zeros((0, 2 * n + 1)), np.zeros((0, n, n))
    rng = np.random.default_rng(40 + n)
    nd = n + 2
    for tip in (0.1, 0.2, 0.3):
        x = _bent_state(model, tip, rng)
        ref = model.rhs(0.0, x, 0.0)[nd:]
        M = model.mass_matrix(x)
        norm = np.sqrt(ref @ M @ ref)
        got = plant.rhs(0.0, x, 0.0)[nd:]
        assert np.sqrt((got - ref) @ M @ (got - ref)) < 3e-12 * norm
        out = np.empty(model.layout.size)
        pk.rhs(0.0, x, 0.0, *no_bend, np.zeros(5), 0, out)
        d = out[nd:] - ref
        assert np.sqrt(d @ M @ d) > 1e-3 * norm


@pytest.mark.parametrize("n", [1, 2, 3, 5, 8])
def test_compressed_bending(n):
    """compressed_bending: V_4 = 1/2 sum_j (q^T S_j q)^2 with at most n(n+1)/2 symmetric
    S_j reproduces V_4 and its gradient from the Gauss bending points (measured <= 4e-14
    relative; asserted 1e-13) at random states up to 0.5 L of tip deflection, and the
    kernel gives the same RHS with either form (kinetic-energy norm, measured <= 1.3e-14;
    asserted 3e-12).  None once it would not save points (n = 12: 78 > 64)."""
    model = _model(DAMPED, n)
    S = compressed_bending(model.bending)
    assert S is not None and S.shape[0] <= n * (n + 1) // 2
    np.testing.assert_array_equal(S, S.transpose(0, 2, 1))
    rng = np.random.default_rng(50 + n)
    pb = np.column_stack([model.bending.c, model.bending.d2, model.bending.d1])
    arrays = list(FlexiblePlant(model).arrays())
    a_pts, a_cmp = arrays.copy(), arrays.copy()
    a_pts[8], a_pts[9] = pb, np.zeros((0, n, n))
    a_cmp[8], a_cmp[9] = np.zeros((0, 2 * n + 1)), S
    for _ in range(10):
        x = _state(model, rng, tip=0.5 * DAMPED.length)
        q = x[model.layout.q]
        v4 = model.bending_energy(q) - 0.5 * model.omega2 @ q**2
        f4 = model.bending_force(q) - model.omega2 * q
        sig = np.einsum("jab,a,b->j", S, q, q)
        assert 0.5 * sig @ sig == pytest.approx(v4, rel=1e-13)
        np.testing.assert_allclose(2.0 * np.einsum("j,jab,b->a", sig, S, q), f4, rtol=0,
                                   atol=1e-13 * np.abs(f4).max())
        outs = []
        for arr in (a_pts, a_cmp):
            out = np.empty(model.layout.size)
            pk.rhs(0.0, x, 0.1, *arr, np.zeros(5), 0, out)
            outs.append(out[n + 2:])
        d = outs[0] - outs[1]
        M = model.mass_matrix(x)
        assert np.sqrt(d @ M @ d / (outs[0] @ M @ outs[0])) < 3e-12
    assert compressed_bending(ArmModel(DAMPED, 12).bending) is None


@pytest.mark.parametrize("n, tol", [(2, 3e-12), (5, 3e-12), (8, 2e-11)])
def test_compressed_points(n, tol):
    """The kernel's n(n+1)/2 virtual points reproduce the only two point sums the kernel
    needs, sum m D ox D and sum m phi ox D (measured <= 2e-15 relative; asserted 1e-14),
    and the kernel gives the same RHS with them as with the 16 + 4n + 1 Gauss points
    (kinetic-energy norm; measured 3e-13 / 2e-13 / 1.8e-12 for n = 2 / 5 / 8, the
    conditioning of M growing with n; asserted 3e-12 / 3e-12 / 2e-11)."""
    model = _model(DAMPED, n)
    pts = model.points
    s, phi, D = model.kernel_points
    assert s.size == n * (n + 1) // 2 < pts.size
    assert np.all(np.abs(s) == 1.0)
    dd_ref = np.einsum("k,kij,kab->ijab", pts.m, pts.D, pts.D)
    pd_ref = np.einsum("k,ki,kab->iab", pts.m, pts.phi, pts.D)
    dd = np.einsum("k,kij,kab->ijab", s, D, D)
    pd = np.einsum("k,ki,kab->iab", s, phi, D)
    assert np.abs(dd - dd_ref).max() < 1e-14 * np.abs(dd_ref).max()
    assert np.abs(pd - pd_ref).max() < 1e-14 * np.abs(pd_ref).max()
    # the same RHS through the kernel with the plain Gauss points
    plain = ArmModel(DAMPED, n, "stiffened")
    plain.link.__dict__["kernel_points"] = (pts.m, pts.phi, pts.D)  # cached_property override
    assert compressed_points(pts) is not None
    rng = np.random.default_rng(5)
    for _ in range(10):
        x = _state(model, rng, tip=0.3)
        a = FlexiblePlant(model).rhs(0.0, x, 0.1)[n + 2:]
        b = FlexiblePlant(plain).rhs(0.0, x, 0.1)[n + 2:]
        M = model.mass_matrix(x)
        assert np.sqrt((a - b) @ M @ (a - b) / (b @ M @ b)) < tol


@pytest.mark.parametrize("n", [1, 2, 4, 6])
def test_mass_points_converged(n):
    """The reference's 16 + 4n Gauss points (+ tip) give M and the velocity forces of the
    ModeSet's own 96 + 6 ceil(beta_L) point rule, and so does the minimum 8 + 4n
    (measured <= 5e-15 relative to the largest entry; asserted 1e-13).  D(x) by the nested
    rule matches scipy quad (1e-13) and D(L) is the ModeSet's slope Gram matrix."""
    model = ArmModel(DAMPED, n, "stiffened")
    rng = np.random.default_rng(n)
    fine = ArmModel(DAMPED, n, "stiffened")
    fine.link.__dict__["points"] = foreshortening_points(
        fine.modes, int(96 + 6 * np.ceil(fine.modes.beta_L.max())))
    coarse = ArmModel(DAMPED, n, "stiffened")
    coarse.link.__dict__["points"] = foreshortening_points(coarse.modes, 8 + 4 * n)
    for _ in range(5):
        x = _state(model, rng, tip=0.5 * DAMPED.length)
        for other in (fine, coarse):
            for f in ("mass_matrix", "velocity_forces"):
                a, b = getattr(model, f)(x), getattr(other, f)(x)
                assert np.abs(a - b).max() < 1e-13 * np.abs(b).max()
    L = DAMPED.length
    np.testing.assert_allclose(model.points.D[-1], model.modes.slope_gram, rtol=0,
                               atol=1e-14 * np.abs(model.modes.slope_gram).max())
    xs = np.array([0.3, 1.1, L])
    D = slope_integral(model.modes, xs)
    for k, xk in enumerate(xs):
        for i in range(n):
            val, _ = quad(lambda s, i=i: model.modes.shape(s, 1)[i] ** 2, 0.0, xk,
                          epsabs=0, epsrel=1e-13, limit=200)
            assert D[k, i, i] == pytest.approx(val, rel=1e-13)


@pytest.mark.parametrize("n", [1, 2, 4, 6, 12])
def test_bending_points_converged(n):
    """V_4 and its gradient from the 16 + 4n bending points equal those of the ModeSet's
    96 + 6 ceil(beta_L) point rule, and so does the minimum 8 + 4n (measured <= 7e-14
    relative to the largest entry; asserted 1e-12), at random states with up to 0.5 L of
    tip deflection, while 4n points are visibly short (1e-4 at n = 1 to 3e-10 at n = 12).
    One entry of the quartic tensor int EI phi_i'' phi_j'' phi_i' phi_j' against scipy
    quad (1e-12)."""
    model = ArmModel(DAMPED, n, "stiffened")
    assert model.bending.size == 16 + 4 * n
    modes = model.modes

    def terms(nb, q):
        b = bending_points(modes, nb)
        kap, sl = b.d2 @ q, b.d1 @ q
        return np.concatenate([[0.5 * b.c @ (kap * kap * sl * sl)],
                               (b.c * kap * sl * sl) @ b.d2 + (b.c * kap * kap * sl) @ b.d1])

    rng = np.random.default_rng(n)
    fine = int(96 + 6 * np.ceil(modes.beta_L.max()))
    short = []
    for _ in range(5):
        x = _state(model, rng, tip=0.5 * DAMPED.length)
        q = x[model.layout.q]
        ref = terms(fine, q)
        ours = np.concatenate([[model.bending_energy(q) - 0.5 * model.omega2 @ q**2],
                               model.bending_force(q) - model.omega2 * q])
        for got in (ours, terms(8 + 4 * n, q)):
            assert np.abs(got - ref).max() < 1e-12 * np.abs(ref).max()
        short.append(np.abs(terms(4 * n, q) - ref).max() / np.abs(ref).max())
    assert max(short) > 1e-11, short
    # one entry of the quartic tensor int EI phi_i'' phi_j'' phi_k' phi_l' by quad
    b = model.bending
    i, j = 0, n - 1

    def integrand(s):
        d1, d2 = modes.shape(s, 1), modes.shape(s, 2)
        return DAMPED.bending_stiffness * d2[i] * d2[j] * d1[i] * d1[j]

    edges = np.linspace(0.0, DAMPED.length, 9)
    val = sum(quad(integrand, a, c, epsabs=0, epsrel=1e-12, limit=200)[0]
              for a, c in zip(edges[:-1], edges[1:], strict=True))
    ours = b.c @ (b.d2[:, i] * b.d2[:, j] * b.d1[:, i] * b.d1[:, j])
    assert ours == pytest.approx(val, rel=1e-12)


def _exact_curvature_energy(model, q, npts=400):
    """1/2 int EI kappa^2 dx with the exact curvature kappa = u'' / sqrt(1 - u'^2) of the
    inextensible beam (x arc length, u' = sin alpha), by a fine Gauss rule of its own."""
    p = model.params
    g, w = np.polynomial.legendre.leggauss(npts)
    x = 0.5 * p.length * (g + 1.0)
    u1 = q @ model.modes.shape(x, 1)
    u2 = q @ model.modes.shape(x, 2)
    assert np.all(np.abs(u1) < 1.0)
    return 0.5 * p.bending_stiffness * (u2**2 / (1.0 - u1**2)) @ (0.5 * p.length * w)


@pytest.mark.parametrize("n", [1, 2, 4, 6])
def test_bending_energy_is_the_exact_curvature_to_fourth_order(n):
    """V_b of "stiffened" against 1/2 int EI u''^2 / (1 - u'^2), the energy of the exact
    curvature: along q = eps q0 (q0: 15 cm at the tip along mode 1, plus up to 1 cm / i^2
    along mode i; max slope 0.28-0.48) the relative difference falls as eps^4 (the first
    neglected term, u''^2 u'^4, is O(u'^4) relative: orders measured 4.00-4.10), while the
    small-slope energy 1/2 q^T Omega^2 q of the other models is off by O(eps^2) (orders
    2.00-2.06).  At eps = 1: V_b within 0.06-0.9 % of the exact energy, small slope
    1.7-7.5 %; at eps = 1/8 (2 cm), 2e-6 to 3e-5 against 1e-3 to 4e-3; always below
    3 (small-slope error)^2 (measured ratio 1.4-2.2)."""
    model = _model(DAMPED, n)
    rng = np.random.default_rng(n)
    q0 = np.zeros(n)
    q0[0] = 0.15 / model.modes.tip[0]
    q0[1:] = (rng.uniform(-1, 1, n - 1) * 0.01 / np.abs(model.modes.tip[1:])
              / np.arange(2, n + 1) ** 2)
    ours, small = [], []
    for k in range(6):
        q = 2.0**-k * q0
        exact = _exact_curvature_energy(model, q)
        ours.append(abs(model.bending_energy(q) / exact - 1.0))
        small.append(abs(0.5 * model.omega2 @ q**2 / exact - 1.0))
        for other in ("stiffened_second_order", "paper", "linear"):
            assert _model(DAMPED, n, other).bending_energy(q) == pytest.approx(
                0.5 * model.omega2 @ q**2, rel=1e-15)
    ours, small = np.array(ours), np.array(small)
    assert ours[0] < 1e-2 and small[0] > 1e-2
    assert np.all(ours < 3.0 * small**2)
    assert np.all(np.abs(_orders(ours) - 4.0) < 0.15), _orders(ours)
    assert np.all(np.abs(_orders(small) - 2.0) < 0.1), _orders(small)
    # the gradient: bending_force is dV_b/dq (complex step), potential_forces its extension
    q = q0
    g = np.array([model.bending_energy(q + 1e-30j * e).imag / 1e-30 for e in np.eye(n)])
    np.testing.assert_allclose(model.bending_force(q), g, rtol=1e-13,
                               atol=1e-14 * np.abs(g).max())
    x = model.rest_state(0.2)
    x[0] += 1e-3
    x[model.layout.q] = q
    f = model.potential_forces(x)
    np.testing.assert_allclose(f[2:], g, rtol=1e-13, atol=1e-14 * np.abs(g).max())
    np.testing.assert_allclose(f[:2], (model.stiffness_matrix() @ x[:n + 2])[:2], rtol=1e-14)


# --- structure -------------------------------------------------------------------------
def test_rest_and_outputs():
    """At q = 0 the link block is [[I0, h^T], [h, I]] (the same M as the other models,
    1e-14) and the velocity forces vanish; the tip position is R(theta) p(L)."""
    for n in (1, 2, 3):
        m = _model(DAMPED, n)
        p = _model(DAMPED, n, "paper")
        x = m.rest_state(0.7)
        x[m.layout.dtheta_J] = 5.0
        np.testing.assert_allclose(m.mass_matrix(x), p.mass_matrix(x), rtol=0, atol=1e-14)
        np.testing.assert_allclose(m.velocity_forces(x), 0.0, atol=1e-15)
    m = _model(DAMPED, 3)
    rng = np.random.default_rng(4)
    x = _state(m, rng, tip=0.3)
    q, th = x[m.layout.q], x[1]
    pts = m.points
    a, b = pts.x[-1] - 0.5 * q @ pts.D[-1] @ q, pts.phi[-1] @ q
    np.testing.assert_allclose(m.tip_position(x),
                               [a * np.cos(th) - b * np.sin(th), a * np.sin(th) + b * np.cos(th)],
                               rtol=1e-14)
    # energy() is 1/2 v^T M v + V, with M the documented sum over the points and V the
    # gear spring plus 1/2 int EI u''^2 (1 + u'^2) (own 300-point Gauss rule)
    v = x[m.n_modes + 2:]
    g, w = np.polynomial.legendre.leggauss(300)
    xs, ws = 0.5 * m.params.length * (g + 1.0), 0.5 * m.params.length * w
    u1, u2 = q @ m.modes.shape(xs, 1), q @ m.modes.shape(xs, 2)
    Vb = 0.5 * m.params.bending_stiffness * (u2**2 * (1.0 + u1**2)) @ ws
    assert Vb == pytest.approx(m.bending_energy(q), rel=1e-13)
    assert Vb > 1.01 * 0.5 * m.omega2 @ q**2  # the quartic term is not negligible here
    V = 0.5 * m.params.gear_stiffness * (x[0] / m.params.gear_ratio - x[1]) ** 2 + Vb
    assert m.energy(x) == pytest.approx(0.5 * v @ m.mass_matrix(x) @ v + V, rel=1e-13)


@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 4), u=st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4),
       rates=st.lists(st.floats(-50, 50), min_size=6, max_size=6))
def test_mass_matrix_spd_large_deflection(n, u, rates):
    """'stiffened': M(q) is SPD for any q with |u_tip| up to 0.5 L (where the second-order
    model is indefinite beyond a few mm to 7 cm), and the hub's effective inertia (the
    Schur complement of the modal block) never drops below its own inertia J_J, since
    M = J_J e1 e1^T + (positive semidefinite)."""
    m = _model(TABLE_I, n)
    x = np.zeros(m.layout.size)
    x[m.layout.q] = np.array(u[:n]) * 0.5 * TABLE_I.length / (n * np.abs(m.modes.tip))
    x[m.layout.size // 2:] = rates[: m.layout.size // 2]
    assert abs(m.tip_deflection(x)) <= 0.5 * TABLE_I.length * (1 + 1e-12)
    M = m.mass_matrix(x)
    assert np.array_equal(M, M.T)
    np.linalg.cholesky(M)
    assert np.linalg.eigvalsh(M).min() > 0
    L = M[1:, 1:]
    schur = L[0, 0] - L[0, 1:] @ np.linalg.solve(L[1:, 1:], L[1:, 0])
    assert schur >= TABLE_I.joint_inertia * (1 - 1e-9)


def test_second_order_model_loses_definiteness_where_stiffened_does_not():
    """Table I, n = 2, 15 cm of tip deflection along mode 1 (the paper's reference): the
    second-order model's M is indefinite, the consistent one's is not."""
    s, t = _model(TABLE_I, 2), _model(TABLE_I, 2, "stiffened_second_order")
    x = s.rest_state()
    x[2] = 0.15 / s.modes.tip[0]
    assert np.linalg.eigvalsh(t.mass_matrix(x)).min() < 0
    assert np.linalg.eigvalsh(s.mass_matrix(x)[1:, 1:]).min() > 1e-5


# --- agreement with the second-order model --------------------------------------------------
def _orders(errs):
    e = np.asarray(errs)
    return np.log2(e[:-1] / e[1:])


@pytest.mark.parametrize("n", [1, 2, 3])
def test_second_order_agreement(n):
    """With (q, dq) = eps (q0, dq0), hub rate 3 rad/s, accelerations (1, eps ddq0): the two
    models differ by O(eps^3) in T, O(eps^4) in M11 (M11 = I0 + q^T (M_u - G) q + O(q^4)),
    O(eps^3) in the hub equation (whose second-order terms are eps^2) and O(eps^2) in the
    modal equations (whose terms are eps^1): they agree in every term the second-order
    model keeps, G included.  Measured orders -> 3.0 / 4.0 / 3.0 / 2.0 over eps = 2^-k;
    asserted >= 2.9 / 3.9 / 2.9 / 1.9.  A model without G (paper) differs at order 2 in
    the hub equation, as a control.  The bending energies differ by the quartic
    curvature term alone, exactly eps^4 V_4(q0)."""
    s, t, p = (_model(DAMPED, n, nl) for nl in ("stiffened", "stiffened_second_order", "paper"))
    rng = np.random.default_rng(7)
    q0 = rng.uniform(-1, 1, n) * 0.05 / np.abs(s.modes.tip) / n
    dq0 = rng.uniform(-1, 1, n) * 0.5
    ddq0 = rng.uniform(-1, 1, n) * 5.0
    dT, dV, dM11, dhub, dmodal, dhub_paper = [], [], [], [], [], []
    for k in range(2, 11):
        eps = 2.0**-k
        x = s.rest_state(0.2)
        x[s.layout.q] = eps * q0
        x[s.layout.dtheta_J] = 3.0
        x[s.layout.dq] = eps * dq0
        acc = np.concatenate([[0.0, 1.0], eps * ddq0])

        def residual(m, x=x, acc=acc):
            return m.mass_matrix(x) @ acc + m.velocity_forces(x)

        dT.append(abs(s.kinetic_energy(x) - t.kinetic_energy(x)))
        dV.append(s.bending_energy(eps * q0) - t.bending_energy(eps * q0))
        dM11.append(abs(s.mass_matrix(x)[1, 1] - t.mass_matrix(x)[1, 1]))
        r = residual(s) - residual(t)
        dhub.append(abs(r[1]))
        dmodal.append(np.abs(r[2:]).max())
        dhub_paper.append(abs(residual(s)[1] - residual(p)[1]))
    # eps = 2^-2 .. 2^-5 for M11 (later it is rounding), 2^-5 .. 2^-10 for the rest
    # (pre-asymptotic before: at eps = 1/4 mode 2 deflects the tip by 1 cm)
    assert np.all(_orders(dM11[:4]) > 3.9), _orders(dM11)
    v4 = s.bending_energy(q0) - 0.5 * s.omega2 @ q0**2
    assert v4 > 0
    np.testing.assert_allclose(dV, v4 * 2.0 ** (-4.0 * np.arange(2, 11)), rtol=1e-6)
    assert np.all(_orders(dT[3:]) > 2.9), _orders(dT)
    assert np.all(_orders(dhub[3:]) > 2.9), _orders(dhub)
    assert np.all(_orders(dmodal[3:]) > 1.9), _orders(dmodal)
    assert np.all(np.abs(_orders(dhub_paper[3:]) - 2.0) < 0.1), _orders(dhub_paper)


def test_second_order_expansion_is_m_u_minus_g():
    """Along any direction v, M11(t v) = M11(0) + t^2 v^T (M_u - G) v + t^4 c4 exactly (a
    polynomial: a^2 + b^2 with a = x - t^2 v^T D v / 2, b = t phi.v), so two values of t
    give v^T (M_u - G) v; checked for e_i and e_i + e_j, i.e. every entry (1e-9)."""
    m = _model(DAMPED, 3)
    C = m.modes.displacement_gram - m.modes.geometric_stiffness
    m0 = m.mass_matrix(m.rest_state())[1, 1]

    def quad_coeff(v):
        f = []
        for t in (0.01, 0.02):
            x = m.rest_state()
            x[m.layout.q] = t * v
            f.append(m.mass_matrix(x)[1, 1] - m0)
        # f(t) = A t^2 + B t^4 at t1 = 0.01, t2 = 2 t1
        return (16.0 * f[0] - f[1]) / (12.0 * 0.01**2)

    E = np.eye(3)
    for i in range(3):
        assert quad_coeff(E[i]) == pytest.approx(C[i, i], rel=1e-9)
        for j in range(i + 1, 3):
            cij = 0.5 * (quad_coeff(E[i] + E[j]) - C[i, i] - C[j, j])
            assert cij == pytest.approx(C[i, j], rel=1e-8, abs=1e-10 * np.abs(C).max())


# --- sympy re-derivation from the kinematics ------------------------------------------------
@functools.lru_cache(maxsize=4)
def _lagrange(n):
    """Lagrange's equations of the foreshortening model for n modes, derived by sympy.

    Per unit of the link's mass measure (rho A dx on [0, L] plus m_p at L): the point has
    a = X - 1/2 sum D_ij q_i q_j, b = sum P_i q_i with placeholders X = x, P_i = phi_i(x),
    D_ij = D_ij(x); its velocity in the rotating basis is (da - dth b, db + dth a).  |v|^2
    is a polynomial in the placeholders whose monomials (all of degree 2) become the
    modal integrals I[X X], I[X P_i], I[P_i D_jk], I[D_ij D_kl], ...; T adds
    1/2 J_J dth^2 + 1/2 J_p (dth + sum phi_i'(L) dq_i)^2 + 1/2 J_M dth_M^2.
    The bending energy is 1/2 int EI u''^2 (1 + u'^2) dx: 1/2 sum w2_i q_i^2 plus
    1/2 int EI (sum B_i q_i)^2 (sum S_i q_i)^2 with placeholders B_i = phi_i''(x),
    S_i = phi_i'(x), whose monomials (degree 4) become the integrals E[B_i B_j S_k S_l]
    over the beam with the measure EI dx.
    Returns M (Hessian of T in the rates), f (right side), the symbols, and the integrals
    (of the mass measure, and of EI dx).
    """
    Q = sp.symbols(f"Q0:{n + 2}")
    V = sp.symbols(f"V0:{n + 2}")
    q, dq, dth = Q[2:], V[2:], V[1]
    X = sp.Symbol("X")
    P = sp.symbols(f"P0:{n}")
    D = {}
    for i in range(n):
        for j in range(i, n):
            D[i, j] = D[j, i] = sp.Symbol(f"D{i}{j}")
    a = X - sp.Rational(1, 2) * sum(D[i, j] * q[i] * q[j] for i in range(n) for j in range(n))
    b = sum(P[i] * q[i] for i in range(n))
    da = sum(sp.diff(a, q[i]) * dq[i] for i in range(n))
    db = sum(sp.diff(b, q[i]) * dq[i] for i in range(n))
    v2 = sp.expand((da - dth * b) ** 2 + (db + dth * a) ** 2)
    placeholders = [X, *P, *sorted(set(D.values()), key=str)]
    poly = sp.Poly(v2, *placeholders)
    integrals = {}
    T_link = 0
    for monom, coeff in poly.terms():
        assert sum(monom) == 2  # every term is a product of two point functions
        key = tuple(sorted((sym for sym, k in zip(placeholders, monom, strict=True)
                            for _ in range(k)), key=str))
        I = integrals.setdefault(key, sp.Symbol("I_" + "_".join(map(str, key))))
        T_link += coeff * I
    JM, JJ, Jp, K, Ngr, cJ, cM = sp.symbols("J_M J_J J_p K N c_J c_M")
    cq = sp.symbols(f"c0:{n}")
    w2 = sp.symbols(f"w2_0:{n}")
    dL = sp.symbols(f"dL0:{n}")
    tauM, tauJ = sp.symbols("tau_M tau_J")
    half = sp.Rational(1, 2)
    psi = dth + sum(dL[i] * dq[i] for i in range(n))
    T = half * JM * V[0] ** 2 + half * JJ * dth**2 + half * T_link + half * Jp * psi**2
    Bs = sp.symbols(f"B0:{n}")
    Ss = sp.symbols(f"S0:{n}")
    v4 = sp.expand(sum(Bs[i] * q[i] for i in range(n)) ** 2
                   * sum(Ss[i] * q[i] for i in range(n)) ** 2)
    bend_integrals = {}
    V4 = 0
    bplace = [*Bs, *Ss]
    for monom, coeff in sp.Poly(v4, *bplace).terms():
        assert sum(monom) == 4
        key = tuple(sorted((sym for sym, k in zip(bplace, monom, strict=True)
                            for _ in range(k)), key=str))
        E = bend_integrals.setdefault(key, sp.Symbol("E_" + "_".join(map(str, key))))
        V4 += coeff * E
    Vp = (half * K * (Q[0] / Ngr - Q[1]) ** 2 + half * sum(w2[i] * q[i] ** 2 for i in range(n))
          + half * V4)
    R = (half * cJ * (V[0] / Ngr - V[1]) ** 2 + half * cM * V[0] ** 2
         + half * sum(cq[i] * dq[i] ** 2 for i in range(n)))
    M, f = lagrange_equations(T, Vp, R, [tauM, tauJ] + [0] * n, Q, V)
    syms = dict(JM=JM, JJ=JJ, Jp=Jp, K=K, N=Ngr, cJ=cJ, cM=cM, cq=cq, w2=w2, dL=dL,
                tauM=tauM, tauJ=tauJ, X=X, P=P, D=D, B=Bs, S=Ss)
    return M, f, Q, V, syms, (integrals, bend_integrals)


def _measure(modes, npts=200):
    """Nodes and masses of rho A dx on [0, L] (own Gauss rule) plus m_p at L, with
    x, phi(x) and D(x) at the nodes, D by adaptive quadrature (scipy quad)."""
    p = modes.params
    n = modes.n
    g, w = np.polynomial.legendre.leggauss(npts)
    x = np.append(0.5 * p.length * (g + 1.0), p.length)
    m = np.append(0.5 * p.length * w * p.rho_a, p.tip_mass)
    phi = modes.shape(x)
    D = np.empty((n, n, x.size))
    for i in range(n):
        for j in range(i, n):
            def f(s, i=i, j=j):
                d = modes.shape(s, 1)
                return d[i] * d[j]
            # integrate from the previous node: quad over short intervals, accumulated
            acc, prev = 0.0, 0.0
            for k, xk in enumerate(x):
                acc += quad(f, prev, xk, epsabs=0.0, epsrel=1e-13, limit=100)[0]
                prev = xk
                D[i, j, k] = D[j, i, k] = acc
    return x, m, phi, D


def _sympy_accelerations(model):
    M, f, Q, V, s, (integrals, bend_integrals) = _lagrange(model.n_modes)
    p, modes = model.params, model.modes
    n = modes.n
    x, m, phi, D = _measure(modes)
    values = {s["X"]: x}
    for i in range(n):
        values[s["P"][i]] = phi[i]
        for j in range(i, n):
            values[s["D"][i, j]] = D[i, j]
    num = {s["JM"]: p.motor_inertia, s["JJ"]: p.joint_inertia, s["Jp"]: p.tip_inertia,
           s["K"]: p.gear_stiffness, s["N"]: p.gear_ratio, s["cJ"]: p.joint_damping,
           s["cM"]: p.motor_damping}
    for i in range(n):
        num[s["cq"][i]] = 2.0 * p.damping_ratios(n)[i] * modes.omega[i]
        num[s["w2"][i]] = modes.omega[i] ** 2
        num[s["dL"][i]] = float(modes.shape(p.length, 1)[i])
    for key, sym in integrals.items():
        num[sym] = float(np.prod([values[k] for k in key], axis=0) @ m)
    # the bending integrals: EI dx on [0, L], own 200-point Gauss rule
    g, w = np.polynomial.legendre.leggauss(200)
    xb = 0.5 * p.length * (g + 1.0)
    cb = 0.5 * p.length * w * p.bending_stiffness
    bvals = {}
    for i in range(n):
        bvals[s["B"][i]] = modes.shape(xb, 2)[i]
        bvals[s["S"][i]] = modes.shape(xb, 1)[i]
    for key, sym in bend_integrals.items():
        num[sym] = float(np.prod([bvals[k] for k in key], axis=0) @ cb)
    return numeric_accelerations(M, f, [*Q, *V, s["tauM"], s["tauJ"]], num)


@pytest.mark.parametrize("n", [1, 2])
def test_accelerations_match_sympy_lagrange(n):
    """ArmModel.accelerations ('stiffened') vs Lagrange's equations that sympy derives from
    T of the kinematics and V = 1/2 K delta^2 + 1/2 int EI u''^2 (1 + u'^2), with the modal
    integrals computed independently (200-point Gauss rules, D(x) by scipy quad).
    Damping, tip rotary inertia and both torques on; tip deflections up to 15 cm and hub
    rates up to 10 rad/s.  Per-component relative error measured <= 3.5e-12 (n = 1) and
    1.3e-12 (n = 2); asserted 1e-9.  Without its quartic bending term the model would be
    off by 0.28 (n = 1) and 1.7 (n = 2) relative somewhere (the second-order model by 1.4
    and 5.7)."""
    model = ArmModel(DAMPED, n, "stiffened")
    acc = _sympy_accelerations(model)
    # not vacuous: the second-order model is far off at these states, and so is the
    # stiffened model without its quartic bending term
    t = ArmModel(DAMPED, n, "stiffened_second_order")
    flat = ArmModel(DAMPED, n, "stiffened")
    flat.link.__dict__["bending"] = dataclasses.replace(flat.bending,
                                                   c=np.zeros_like(flat.bending.c))
    rng = np.random.default_rng(17)
    worst, gap_t, gap_flat = 0.0, 0.0, 0.0
    for _ in range(15):
        x = _state(model, rng, tip=0.15)
        tm, tj = rng.uniform(-0.1, 0.1), rng.uniform(-1, 1)
        ours = model.accelerations(x, tm, tj)
        ref = acc(x, tm, tj)
        np.testing.assert_allclose(ours, ref, rtol=1e-9, atol=0)
        worst = max(worst, np.max(np.abs(ours - ref) / np.abs(ref)))
        gap_t = max(gap_t, np.max(np.abs(t.accelerations(x, tm, tj) - ref) / np.abs(ref)))
        gap_flat = max(gap_flat, np.max(np.abs(flat.accelerations(x, tm, tj) - ref)
                                        / np.abs(ref)))
    assert gap_t > 1e-3 and gap_flat > 1e-3


# --- energy -----------------------------------------------------------------------------
@pytest.mark.long          # ~18 s of DOP853 on the readable link: make test-long
def test_energy_conserved_dop853():
    """Undamped, unforced, soft drive, n = 2: tip deflected 15 cm along mode 1 (plus 1.5 cm
    the other way along mode 2) and the hub turning at 6 rad/s; E(t) constant over 10 s with
    DOP853, rtol 1e-10.  Measured max drift 1.6e-9 relative; asserted < 1e-7.  The motion
    is large: the hub turns 60 rad, the tip deflection spans 0.54 m and the quartic
    bending energy V_4 reaches 5 % of E."""
    model = _model(SOFT, 2)
    x0 = model.rest_state(0.3)
    x0[2] = 0.15 / model.modes.tip[0]
    x0[3] = -0.015 / model.modes.tip[1]
    x0[model.layout.dtheta_J] = 6.0
    x0[model.layout.dtheta_M] = model.params.gear_ratio * 6.0
    drift, sol = dop853_energy_run(model, x0)
    assert drift < 1e-7
    assert np.ptp(sol.y[1]) > 10.0
    assert np.ptp(model.tip_deflection(sol.y.T)) > 0.15


def test_energy_rk4_compiled():
    """The compiled loop (RK4, omega_max h = 0.25), Table I, 2 s, zero torque, 10 cm of tip
    deflection, hub at 2 rad/s, gear pre-loaded so the top (hub-gear) mode starts quiet.
    RK4 only loses energy, at ~(w h)^6 / 72 per step of what sits in the top mode.
    Measured max |drift| 6.8e-10 (7e-12 at omega h = 0.1; 6.2e-8 and 6.5e-10 before the
    quartic bending term, which changes what the nonlinear coupling feeds into the top
    mode); asserted 1e-7, and no gain."""
    model = _model(TABLE_I, 2)
    x0 = model.rest_state()
    x0[2] = 0.1 / model.modes.tip[0]
    x0[model.layout.dtheta_J] = 2.0
    x0[model.layout.dtheta_M] = model.params.gear_ratio * 2.0
    # gear pre-load: zero amplitude in the top mode of the linearised chain
    M = model.mass_matrix(model.rest_state())
    _, vecs = eigh(model.stiffness_matrix(), M)
    mv = M @ vecs[:, -1]
    x0[0] = -(mv[1:] @ x0[1:4]) / mv[0]
    res = simulate(FlexiblePlant(model), OpenLoop([0.0], [0.0], model), 2.0, x0=x0,
                   integrator=RK4(omega_h=0.25))
    assert res.success
    E = np.array([model.energy(y) for y in res.y])
    drift = (E - E[0]) / E[0]
    assert np.abs(drift).max() < 1e-7
    assert drift.max() < 1e-12


# --- Campbell behaviour ----------------------------------------------------------------
def test_campbell():
    """chain_frequencies(hub_speed=W): 'stiffened' raises the first frequency with W,
    'paper' lowers it (and 'linear' leaves it).  The stiffened models share the
    linearisation about a steady spin, and for 'stiffened' it is what the complex-step
    linearisation of the full nonlinear RHS gives about that spin (1e-9)."""
    speeds = [0.0, 2.0, 5.0, 10.0, 15.0]
    w = {nl: np.array([_model(TABLE_I, 2, nl).chain_frequencies(hub_speed=W)[0]
                       for W in speeds]) for nl in NONLINEARITIES}
    assert np.all(np.diff(w["stiffened"]) > 0)
    assert np.all(np.diff(w["paper"]) < 0)
    np.testing.assert_allclose(w["linear"], w["linear"][0], rtol=1e-12)
    # the same up to rounding in M at rest (sums over points vs modal constants)
    np.testing.assert_allclose(w["stiffened"], w["stiffened_second_order"], rtol=1e-10)
    m = _model(TABLE_I, 2)
    for W in (5.0, 15.0):
        x0 = m.rest_state()
        x0[m.layout.dtheta_J] = W
        x0[m.layout.dtheta_M] = m.params.gear_ratio * W
        A, _ = m.linearize(x0)
        ev = np.linalg.eigvals(A)
        lin = np.sort(np.abs(ev.imag))[2::2]  # drop the rigid-body double zero
        np.testing.assert_allclose(lin, m.chain_frequencies(hub_speed=W), rtol=1e-9)
