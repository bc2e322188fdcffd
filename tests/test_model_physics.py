"""Physics of ArmModel: chain frequencies vs an FE oracle, mass matrix, equations of motion
re-derived with sympy from the paper's energies, energy conservation and dissipation,
compiled RHS, linearisation and outputs."""

from __future__ import annotations

import functools

import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.linalg import eigh
from sympy.physics.mechanics import dynamicsymbols

from energy_util import dop853_energy_run
from fe_beam import chain_frequencies as fe_chain
from fe_beam import from_params
from flexarm import (
    NONLINEARITIES,
    TABLE_I,
    ArmModel,
    FlexiblePlant,
    OpenLoop,
    simulate,
)
from lagrange_util import lagrange_equations, numeric_accelerations

# Table I with every optional effect switched on (damping, tip rotary inertia)
DAMPED = TABLE_I.replace(modal_damping=(0.01, 0.03), joint_damping=0.05, motor_damping=1e-4,
                         tip_inertia=2e-4)
DAMPED3 = DAMPED.replace(modal_damping=(0.01, 0.03, 0.02))  # the same, for 3 modes
# A softer drive (gear 300 N m/rad, hub 0.01 kg m^2): the hub-gear mode falls among the
# link modes, so joint and link flexibility interact strongly and the convergence of the
# assumed modes is slow enough to be seen.  Also non-stiff: used for long integrations.
SOFT = TABLE_I.replace(tip_inertia=3e-4, joint_inertia=0.01, gear_stiffness=300.0)


@functools.lru_cache(maxsize=32)
def _model(params, n, nonlinearity="paper"):
    return ArmModel(params, n, nonlinearity)


def _state(model, rng, q_tip=0.05, rate=2.0):
    """A random state: hub angle, modal deflections with tip deflection ~ q_tip, rates."""
    n = model.n_modes
    lay = model.layout
    x = np.zeros(lay.size)
    x[1] = rng.uniform(-3, 3)
    x[lay.q] = rng.uniform(-1, 1, n) * q_tip / (n * np.abs(model.modes.tip))
    x[0] = model.params.gear_ratio * (x[1] + rng.uniform(-1e-3, 1e-3))
    x[lay.dtheta_J] = rng.uniform(-rate, rate)
    x[lay.dtheta_M] = model.params.gear_ratio * (x[lay.dtheta_J] + rng.uniform(-0.1, 0.1))
    x[lay.dq] = rng.uniform(-1, 1, n) * 10 * q_tip
    return x


# --- chain frequencies vs finite elements -----------------------------------------------
@pytest.mark.parametrize("params", [TABLE_I, SOFT], ids=["table1", "soft-drive"])
@pytest.mark.parametrize("locked", [False, True], ids=["free", "motor-locked"])
def test_chain_frequencies_converge_to_fe(params, locked):
    """Assumed-mode chain frequencies converge to the 80-element FE chain.

    The brief asks 0.5 % at n = 6 on the first two; measured at n = 6: Table I 6e-9
    (mode 1), 6e-9 (mode 2); soft drive 1e-9 / 2e-7 / 8e-7 (modes 1-3).  The FE model is
    itself accurate to ~3e-8 (h^4 error plus eigh round-off on the lowest modes): asserted
    |error| < 2e-6 for the first three modes at n = 6, and the error, floored at the FE
    accuracy (1e-7), never grows from n = 2 to n = 6.
    """
    fe = fe_chain(**from_params(params), n_el=80, motor_locked=locked)
    errs = []
    prev = None
    for n in range(2, 7):
        w = _model(params, n).chain_frequencies(motor_locked=locked)[:3]
        assert np.all(np.diff(w) > 0)
        if prev is not None:
            # Rayleigh-Ritz on nested bases: every frequency is non-increasing in n
            assert np.all(w[: len(prev)] <= prev[: len(w)] * (1 + 1e-12))
        prev = w
        errs.append(np.maximum(np.abs(w - fe[: len(w)]) / fe[: len(w)], 1e-7))
    errs = np.array(errs)
    assert np.all(errs[-1] < 2e-6), errs[-1]
    assert np.all(np.diff(errs, axis=0) <= 1e-12), errs


def test_chain_frequencies_structure():
    m = _model(TABLE_I, 3)
    free = m.chain_frequencies()
    locked = m.chain_frequencies(motor_locked=True)
    assert free.shape == (m.n_modes + 1,) and locked.shape == (m.n_modes + 1,)
    # locking the motor adds a constraint: every frequency goes down or stays
    # (interlacing: w_locked_k <= w_free_k); the first mode drops from 29.5 to 19.7 rad/s
    assert np.all(locked <= free * (1 + 1e-12))
    assert free[0] == pytest.approx(29.4745, abs=1e-3)
    assert locked[0] == pytest.approx(19.718, abs=1e-3)
    assert m.max_frequency == free.max()
    # at speed, 'paper' softens the first mode (omega^2 - Omega^2 C), 'stiffened' stiffens
    s = _model(TABLE_I, 3, "stiffened")
    assert m.chain_frequencies(hub_speed=5.0)[0] < free[0]
    assert s.chain_frequencies(hub_speed=5.0)[0] > free[0]
    assert np.allclose(_model(TABLE_I, 3, "linear").chain_frequencies(hub_speed=5.0), free,
                       rtol=1e-12)


# --- mass matrix ------------------------------------------------------------------------
def _check_spd(M):
    assert np.allclose(M, M.T, rtol=0, atol=0)  # symmetric by construction
    np.linalg.cholesky(M)  # raises if not positive definite
    assert np.linalg.eigvalsh(M).min() > 0


@settings(max_examples=40, deadline=None)
@given(nl=st.sampled_from(["paper", "linear"]), n=st.integers(1, 4),
       u=st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4),
       rates=st.lists(st.floats(-50, 50), min_size=6, max_size=6))
def test_mass_matrix_spd(nl, n, u, rates):
    """'paper' / 'linear': M(q) is SPD for any q with |u_tip| up to 0.5 L."""
    m = _model(TABLE_I, n, nl)
    x = np.zeros(m.layout.size)
    # each mode contributes at most 0.5 L / n to the tip: |u_tip| <= 0.5 L
    x[m.layout.q] = np.array(u[:n]) * 0.5 * TABLE_I.length / (n * np.abs(m.modes.tip))
    x[m.layout.size // 2:] = rates[: m.layout.size // 2]
    assert abs(m.tip_deflection(x)) <= 0.5 * TABLE_I.length * (1 + 1e-12)
    M = m.mass_matrix(x)
    _check_spd(M)
    # the Schur complement that the solver divides by is the hub's residual inertia
    assert M[1, 1] - m.h @ m.h >= m.I0 - m.h @ m.h > 0


def _stiffened_margin(m):
    """Residual hub inertia I0 - h.h, and the matrix G - M_u that eats it."""
    return m.I0 - m.h @ m.h, -m.C


@settings(max_examples=40, deadline=None)
@given(n=st.integers(1, 4), u=st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4))
def test_mass_matrix_stiffened_small_deflection(n, u):
    """'stiffened_second_order' is SPD for small deflections.

    The brief suggested |q_i| <= 0.01; that is NOT small enough: for Table I, n = 2,
    q = (0, 0.01) already makes M indefinite (q^T (G - M_u) q = 1.4e-3 > I0 - h.h =
    2.8e-4; the second mode's slope is large).  The guaranteed box is
    |q_i| <= sqrt((I0 - h.h) / sum|G - M_u|): 0.097, 4.0e-3, 1.2e-3, 5.7e-4 for
    n = 1..4 (tested here; it shrinks with n because I0 - h.h -> J_J as the modes
    carry more of the link's inertia).  The exact criterion is in the next test.
    """
    m = _model(TABLE_I, n, "stiffened_second_order")
    margin, GM = _stiffened_margin(m)
    r = 0.99 * np.sqrt(margin / np.abs(GM).sum())
    x = np.zeros(m.layout.size)
    x[m.layout.q] = np.array(u[:n]) * r
    _check_spd(m.mass_matrix(x))


@settings(max_examples=50, deadline=None)
@given(n=st.integers(1, 3), u=st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),
       scale=st.floats(0.0, 0.1))
def test_mass_matrix_stiffened_loses_definiteness(n, u, scale):
    """Documents the limit of the second-order stiffened model: M is positive definite
    exactly while q^T (G - M_u) q < I0 - h^T h, indefinite beyond."""
    m = _model(TABLE_I, n, "stiffened_second_order")
    margin, GM = _stiffened_margin(m)
    q = np.array(u[:n]) * scale
    x = np.zeros(m.layout.size)
    x[m.layout.q] = q
    lam_min = np.linalg.eigvalsh(m.mass_matrix(x)).min()
    excess = q @ GM @ q - margin
    if abs(excess) < 1e-9:  # on the boundary: singular, nothing to decide
        return
    assert (lam_min > 0) == (excess < 0), (lam_min, excess)


def test_stiffened_threshold_table_i():
    """Numbers behind the model docstring, Table I, two modes."""
    m = _model(TABLE_I, 2, "stiffened_second_order")
    margin, GM = _stiffened_margin(m)
    assert margin == pytest.approx(2.787e-4, rel=1e-3)  # 'about 3e-4 kg m^2'
    # along mode 1 the limit is a ~7.5 cm tip deflection ("roughly 7 cm")
    q1 = np.sqrt(margin / GM[0, 0])
    assert 0.06 < q1 * m.modes.tip[0] < 0.09
    # ... but along mode 2 it is only ~3 mm of tip deflection
    q2 = np.sqrt(margin / GM[1, 1])
    assert q2 * m.modes.tip[1] < 0.005
    for k, qc in ((0, q1), (1, q2)):
        x = np.zeros(m.layout.size)
        x[2 + k] = 0.99 * qc
        assert np.linalg.eigvalsh(m.mass_matrix(x)).min() > 0
        x[2 + k] = 1.01 * qc
        assert np.linalg.eigvalsh(m.mass_matrix(x)).min() < 0
    # the paper model is definite at the same states, and for a 0.35 m tip deflection
    p = _model(TABLE_I, 2, "paper")
    x = np.zeros(p.layout.size)
    x[2] = 0.35 / p.modes.tip[0]
    _check_spd(p.mass_matrix(x))
    x = np.zeros(m.layout.size)
    x[2] = 0.35 / m.modes.tip[0]
    assert np.linalg.eigvalsh(m.mass_matrix(x)).min() < 0


# --- equations of motion re-derived with sympy --------------------------------------------
N_SYM = 2


@functools.lru_cache(maxsize=4)
def _derive(nonlinearity, n=N_SYM):
    """Lagrange's equations from paper eqs. (2), (4), (5), mode shapes kept abstract.

    r(x, t) = R(theta_J) (x + u_x, u), u = sum phi_i(x) q_i(t) (eq. 2); u_x is the axial
    foreshortening -1/2 int_0^x u'^2 for both stiffened models (zero otherwise).  T is eq. (4)
    plus the tip's rotary inertia 1/2 J_p (dtheta + du'(L)/dt)^2; V is eq. (5), plus the
    quartic curvature term 1/2 int EI u''^2 u'^2 for 'stiffened' (its bending energy is
    1/2 int EI u''^2 (1 + u'^2), the exact curvature's to fourth order).  The beam
    integral is taken term by term with the modal integrals left as sympy Integrals.
    'stiffened' keeps T whole, 'stiffened_second_order' to second order in (q, dq);
    'linear' drops the dtheta^2 u^2 term.
    Dissipation: Rayleigh R = c_J/2 (dtheta_M/N - dtheta_J)^2 + c_M/2 dtheta_M^2
    + sum c_i/2 dq_i^2.  Returns M(Q) and the right side f(Q, V, tau): M a = f.
    """
    t = sp.Symbol("t")
    x, L = sp.symbols("x L", positive=True)
    rhoA, mp, Jp, JJ, JM, K, Ngr, EI = sp.symbols("rhoA m_p J_p J_J J_M K N EI",
                                                  positive=True)
    cJ, cM = sp.symbols("c_J c_M", nonnegative=True)
    cq = sp.symbols(f"c_q1:{n + 1}", nonnegative=True)
    tauM, tauJ = sp.symbols("tau_M tau_J")
    thM, thJ = dynamicsymbols("theta_M theta_J")
    q = dynamicsymbols(f"q1:{n + 1}")
    phi = [sp.Function(f"phi{i + 1}") for i in range(n)]
    pL = sp.symbols(f"phiL1:{n + 1}")    # phi_i(L)
    dL = sp.symbols(f"dphiL1:{n + 1}")   # phi_i'(L)
    S, SL = {}, {}                        # S_ij(x) = int_0^x phi_i' phi_j' ds, SL = S(L)
    for i in range(n):
        for j in range(i, n):
            S[i, j] = S[j, i] = sp.Function(f"S{i + 1}{j + 1}")(x)
            SL[i, j] = SL[j, i] = sp.Symbol(f"SL{i + 1}{j + 1}")
    u = sum(phi[i](x) * q[i] for i in range(n))
    uL = sum(pL[i] * q[i] for i in range(n))
    half = sp.Rational(1, 2)
    if nonlinearity in ("stiffened", "stiffened_second_order"):
        ux = -half * sum(S[i, j] * q[i] * q[j] for i in range(n) for j in range(n))
        uxL = -half * sum(SL[i, j] * q[i] * q[j] for i in range(n) for j in range(n))
    else:
        ux = uxL = 0

    def speed2(xx, uu, uxx):
        r = sp.Matrix([(xx + uxx) * sp.cos(thJ) - uu * sp.sin(thJ),
                       (xx + uxx) * sp.sin(thJ) + uu * sp.cos(thJ)])
        v = r.diff(t)
        e = sp.expand(v.dot(v))
        e = sp.expand(e.subs(sp.sin(thJ) ** 2, 1 - sp.cos(thJ) ** 2))
        assert not e.has(sp.sin(thJ)) and not e.has(sp.cos(thJ))  # frame-independent
        return e

    Q = sp.symbols(f"Q0:{n + 2}")
    V = sp.symbols(f"V0:{n + 2}")
    coords = [thM, thJ, *q]
    to_plain = {c.diff(t): v for c, v in zip(coords, V, strict=True)}
    to_plain_q = dict(zip(coords, Q, strict=True))

    def plain(e):
        return e.subs(to_plain).subs(to_plain_q)

    eps = sp.Symbol("eps")

    def order_split(e):
        """Coefficients of eps^k after q -> eps q, dq -> eps dq (k = 0..4)."""
        sub = {Q[k]: eps * Q[k] for k in range(2, n + 2)}
        sub.update({V[k]: eps * V[k] for k in range(2, n + 2)})
        e = sp.expand(e.subs(sub))
        return [e.coeff(eps, k) for k in range(5)]

    beam = plain(speed2(x, u, ux))
    tip = plain(speed2(L, uL, uxL))
    if nonlinearity == "stiffened_second_order":
        beam, tip = (sum(order_split(e)[:3]) for e in (beam, tip))
    elif nonlinearity == "linear":
        def drop(e):
            c = order_split(e)
            assert c[3] == 0 and c[4] == 0
            c2 = sp.expand(c[2])
            return c[0] + c[1] + c2 - c2.coeff(V[1], 2) * V[1] ** 2
        beam, tip = drop(beam), drop(tip)

    def integrate_terms(e):
        out = 0
        for term in sp.Add.make_args(sp.expand(e)):
            fx = sp.Mul(*[fct for fct in sp.Mul.make_args(term) if fct.has(x)])
            rest = sp.Mul(*[fct for fct in sp.Mul.make_args(term) if not fct.has(x)])
            out += rest * sp.integrate(fx, (x, 0, L))
        return out

    psi_dot = V[1] + sum(dL[i] * V[2 + i] for i in range(n))
    T = (half * JM * V[0] ** 2 + half * JJ * V[1] ** 2 + half * rhoA * integrate_terms(beam)
         + half * mp * tip + half * Jp * psi_dot**2)
    upp = sum(sp.Derivative(phi[i](x), (x, 2)) * Q[2 + i] for i in range(n))
    bend = upp**2
    if nonlinearity == "stiffened":
        up = sum(sp.Derivative(phi[i](x), x) * Q[2 + i] for i in range(n))
        bend = upp**2 * (1 + up**2)
    Vpot = half * K * (Q[1] - Q[0] / Ngr) ** 2 + half * EI * integrate_terms(bend)
    R = (half * cJ * (V[0] / Ngr - V[1]) ** 2 + half * cM * V[0] ** 2
         + half * sum(cq[i] * V[2 + i] ** 2 for i in range(n)))
    M, f = lagrange_equations(T, Vpot, R, [tauM, tauJ] + [0] * n, Q, V)
    syms = dict(L=L, rhoA=rhoA, mp=mp, Jp=Jp, JJ=JJ, JM=JM, K=K, N=Ngr, EI=EI, cJ=cJ, cM=cM,
                cq=cq, tauM=tauM, tauJ=tauJ, pL=pL, dL=dL, SL=SL)
    return M, f, Q, V, x, syms


def _gauss(a, b, npts):
    g, w = np.polynomial.legendre.leggauss(npts)
    return a + (b - a) * 0.5 * (g + 1.0), (b - a) * 0.5 * w


def _numeric_integral(integral, modes, npts=200):
    """Value of a symbolic modal integral from the ModeSet's shape functions, by our own
    Gauss rule (not the ModeSet's), with S_ij(x) by a nested Gauss rule."""
    (x,) = integral.variables
    xs, ws = _gauss(0.0, modes.params.length, npts)
    e = integral.function
    vals = {}
    # highest derivatives first: substituting phi' would also rewrite phi'' = (phi')'
    derivs = sorted(e.atoms(sp.Derivative), key=lambda d: -int(d.derivative_count))
    for k, d in enumerate(derivs):
        sym = sp.Symbol(f"_d{k}")
        vals[sym] = modes.shape(xs, int(d.derivative_count))[int(d.expr.func.__name__[3:]) - 1]
        e = e.subs(d, sym)
    for k, fn in enumerate(e.atoms(sp.core.function.AppliedUndef)):
        sym = sp.Symbol(f"_f{k}")
        name = fn.func.__name__
        if name.startswith("phi"):
            vals[sym] = modes.shape(xs)[int(name[3:]) - 1]
        else:
            i, j = int(name[1]) - 1, int(name[2]) - 1
            gi, wi = np.polynomial.legendre.leggauss(60)
            s = xs[:, None] * 0.5 * (gi + 1.0)
            d1 = modes.shape(s, 1)
            vals[sym] = (d1[i] * d1[j]) @ (0.5 * wi) * xs
        e = e.subs(fn, sym)
    syms = list(vals)
    fx = sp.lambdify([x, *syms], e, "numpy")
    return float((fx(xs, *[vals[s] for s in syms]) * np.ones_like(xs)) @ ws)


def _sympy_accelerations(model):
    """Numeric accelerations from the sympy equations with the model's ModeSet plugged in."""
    M, f, Q, V, _, s = _derive(model.nonlinearity, model.n_modes)
    p, m = model.params, model.modes
    num = {s["L"]: p.length, s["rhoA"]: p.rho_a, s["mp"]: p.tip_mass, s["Jp"]: p.tip_inertia,
           s["JJ"]: p.joint_inertia, s["JM"]: p.motor_inertia, s["K"]: p.gear_stiffness,
           s["N"]: p.gear_ratio, s["EI"]: p.bending_stiffness, s["cJ"]: p.joint_damping,
           s["cM"]: p.motor_damping}
    zeta = p.damping_ratios(m.n)
    xs, ws = _gauss(0.0, p.length, 200)
    d1 = m.shape(xs, 1)
    for i in range(m.n):
        num[s["cq"][i]] = 2.0 * zeta[i] * m.omega[i]
        num[s["pL"][i]] = float(m.shape(p.length)[i])
        num[s["dL"][i]] = float(m.shape(p.length, 1)[i])
    for (i, j), sym in s["SL"].items():
        num[sym] = float((d1[i] * d1[j]) @ ws)
    for it in M.atoms(sp.Integral) | f.atoms(sp.Integral):
        num[it] = _numeric_integral(it, m)
    return numeric_accelerations(M, f, [*Q, *V, s["tauM"], s["tauJ"]], num)


# the displacement-field models; "elastica" (the tangent-angle field) has its own sympy
# derivation from the inertial positions in tests/test_elastica.py
DISPLACEMENT_MODELS = tuple(nl for nl in NONLINEARITIES if nl != "elastica")


# "stiffened" is ~14 s of sympy: make test-long
@pytest.mark.parametrize("nonlinearity", [
    pytest.param(nl, marks=pytest.mark.long) if nl == "stiffened" else nl
    for nl in DISPLACEMENT_MODELS])
def test_equations_of_motion_match_sympy_lagrange(nonlinearity):
    """ArmModel.accelerations vs Lagrange's equations derived by sympy from eq. (4)-(5).

    Damping, tip rotary inertia and both torques are on.  Per-component relative error,
    measured 2e-12 (paper, linear, and stiffened, whose foreshortening integrals are
    nested quadratures; without its quartic bending term stiffened would be off by 3e-2);
    asserted 1e-9.  States with 5 cm of tip deflection (2 mm
    for 'stiffened') and 3 rad/s of hub rate make the centrifugal / Coriolis terms
    visible (next test).
    """
    model = ArmModel(DAMPED, N_SYM, nonlinearity)
    acc = _sympy_accelerations(model)
    rng = np.random.default_rng(7)
    for _ in range(15):
        small = nonlinearity == "stiffened_second_order"
        x = _state(model, rng, q_tip=0.002 if small else 0.05, rate=3.0)
        tm, tj = rng.uniform(-0.1, 0.1), rng.uniform(-1, 1)
        ours = model.accelerations(x, tm, tj)
        ref = acc(x, tm, tj)
        np.testing.assert_allclose(ours, ref, rtol=1e-9, atol=0)


def test_sympy_derivation_sees_the_nonlinearity():
    """Guard against a vacuous comparison: the three models differ at the test states."""
    rng = np.random.default_rng(7)
    x = _state(ArmModel(DAMPED, N_SYM), rng, q_tip=0.05, rate=3.0)
    a = {nl: ArmModel(DAMPED, N_SYM, nl).accelerations(x) for nl in NONLINEARITIES}
    assert np.abs(a["paper"][2:] - a["linear"][2:]).max() > 1e-3 * np.abs(a["linear"][2:]).max()
    assert np.abs(a["paper"][2:] - a["stiffened"][2:]).max() > 1e-3 * np.abs(a["paper"][2:]).max()


# --- energy -------------------------------------------------------------------------------
def _power_balance(model, x, tau_M, tau_J):
    """(dE/dt along the flow, the power of the torques minus the dissipation).

    E(x + s f) is a polynomial of degree 4 in s (T has q^T C q dtheta^2), or 6 for
    'stiffened' (its M(q) is quartic in q), so the seven-point central difference is
    exact up to rounding for any step.
    """
    f = model.rhs(0.0, x, tau_M, tau_J)
    h = 1e-4  # large steps lose digits to rounding (E(x + 3hf) >> E), small ones too
    e = [model.energy(x + k * h * f) for k in (-3, -2, -1, 1, 2, 3)]
    dE = (-e[0] + 9.0 * e[1] - 45.0 * e[2] + 45.0 * e[3] - 9.0 * e[4] + e[5]) / (60.0 * h)
    v = x[model.n_modes + 2:]
    supplied = tau_M * v[0] + tau_J * v[1] - v @ model.damping_matrix() @ v
    return dE, supplied


@pytest.mark.parametrize("nonlinearity", NONLINEARITIES)
def test_power_balance(nonlinearity):
    """dE/dt = tau_M dtheta_M + tau_J dtheta_J - v^T D v at random states.

    Checks energy(), rhs() and damping_matrix() against each other with nothing
    integrated.  Measured error <= 1.5e-9 of the largest power term; asserted 1e-7.
    (A 1 % error in the Coriolis term alone gives 7e-6 to 6e-5.)
    """
    model = _model(DAMPED3, 3, nonlinearity)
    rng = np.random.default_rng(3)
    for _ in range(20):
        small = nonlinearity == "stiffened_second_order"
        x = _state(model, rng, q_tip=0.002 if small else 0.05)
        tm, tj = rng.uniform(-0.1, 0.1), rng.uniform(-1, 1)
        dE, supplied = _power_balance(model, x, tm, tj)
        v = x[model.n_modes + 2:]
        scale = abs(tm * v[0]) + abs(tj * v[1]) + v @ model.damping_matrix() @ v
        assert abs(dE - supplied) < 1e-7 * scale


def _energy_x0(model, tip, rate):
    """Beam deflected (tip = `tip` m, first mode) and the hub (and motor) turning."""
    x0 = model.rest_state(0.3)
    x0[2] = tip / model.modes.tip[0]
    if model.n_modes > 1:
        x0[3] = -0.1 * tip / model.modes.tip[1]
    x0[model.layout.dtheta_J] = rate
    x0[model.layout.dtheta_M] = model.params.gear_ratio * rate
    return x0


@pytest.mark.parametrize("nonlinearity, tip", [("paper", 0.2), ("linear", 0.2),
                                               ("stiffened_second_order", 0.01)])
def test_energy_conserved_dop853(nonlinearity, tip):
    """Undamped, unforced: E(t) constant over 10 s with DOP853, rtol 1e-10.

    Run on the SOFT drive (same equations, hub-gear mode at 230 rad/s instead of 5000
    rad/s with Table I, which would take ~60 s per run at this tolerance).  Tip
    deflection 0.2 m (2 cm for the stiffened model, inside its validity, see above), hub
    rate 6 rad/s (Omega^2 is ~10 % of the first modal stiffness).  Measured max drift:
    paper 4.2e-9, linear 2.7e-9, stiffened 5.6e-11; asserted < 1e-7.
    """
    model = _model(SOFT, 2, nonlinearity)
    x0 = _energy_x0(model, tip, 6.0)
    drift, sol = dop853_energy_run(model, x0)
    assert drift < 1e-7
    # the motion is not trivial: the hub angle and tip deflection change a lot
    assert np.ptp(sol.y[1]) > 10.0
    assert np.ptp(model.tip_deflection(sol.y.T)) > tip


def test_energy_conserved_dop853_table_i():
    """The same with Table I (stiff drive, 5234 rad/s top mode), over 0.1 s only.
    Measured drift 2e-11; asserted 1e-7."""
    model = _model(TABLE_I, 2, "paper")
    x0 = _energy_x0(model, 0.1, 6.0)
    sol = solve_ivp(model.rhs, (0.0, 0.1), x0, method="DOP853", rtol=1e-10, atol=1e-12,
                    t_eval=np.linspace(0.0, 0.1, 51))
    E = np.array([model.energy(y) for y in sol.y.T])
    assert np.abs(E - E[0]).max() / E[0] < 1e-7


def _top_mode_free_x0(model, tip, rate):
    """Beam deflection + hub rate, with the gear pre-loaded (theta_M) so that the
    linearised top (hub-gear) mode of the chain starts with zero amplitude."""
    x0 = _energy_x0(model, tip, rate)
    nd = model.n_modes + 2
    M = model.mass_matrix(model.rest_state())
    _, vecs = eigh(model.stiffness_matrix(), M)
    mv = M @ vecs[:, -1]
    x0[0] = -(mv[1:] @ x0[1:nd]) / mv[0]
    return x0


def _rk4_drift(model, x0, omega_h=0.25):
    from flexarm import RK4

    res = simulate(FlexiblePlant(model), OpenLoop([0.0], [0.0], model), 2.0, x0=x0,
                   integrator=RK4(omega_h=omega_h))
    assert res.success
    E = np.array([model.energy(y) for y in res.y])
    return (E - E[0]) / E[0]


@pytest.mark.parametrize("nonlinearity, tip, tol", [("paper", 0.05, 1e-7),
                                                    ("linear", 0.05, 1e-9),
                                                    ("stiffened_second_order", 0.01,
                                                     1e-9)])
def test_energy_rk4_compiled(nonlinearity, tip, tol):
    """The compiled sampled-data loop (RK4, omega_max h = 0.25), Table I, 2 s, zero torque.

    RK4 damps a mode of frequency w by (w h)^6 / 72 of its energy per step; at w h =
    0.25 that is 3.4e-6 per step on the top (hub-gear) mode, ~1e-14 on the second link
    mode (198 rad/s, w h = 0.009).  With the top mode not excited (gear pre-loaded) the
    drift is what the nonlinear coupling feeds into the top mode plus the tiny loss of
    link mode 2: measured paper -1.8e-8, linear -2.6e-10, stiffened -8.4e-11; asserted
    1e-7 / 1e-9 / 1e-9.
    """
    model = _model(TABLE_I, 2, nonlinearity)
    drift = _rk4_drift(model, _top_mode_free_x0(model, tip, 2.0))
    assert np.abs(drift).max() < tol


def test_energy_rk4_top_mode_excited():
    """Naive start (no gear pre-load): the initial beam deflection excites the hub-gear
    mode, whose energy RK4 dissipates.  Measured drift over 2 s: -8.1e-5 (paper) at
    omega h = 0.25, -2.6e-6 at 0.125: RK4 never gains energy, and halving the step cuts
    the loss by ~2^5 = 32 (per-step loss ~ (w h)^6, twice the steps)."""
    model = _model(TABLE_I, 2, "paper")
    x0 = _energy_x0(model, 0.05, 2.0)
    x0[3] = 0.0
    coarse = _rk4_drift(model, x0, 0.25)
    fine = _rk4_drift(model, x0, 0.125)
    assert np.all(coarse <= 1e-12) and np.all(fine <= 1e-12)  # monotone loss, no gain
    assert 1e-6 < -coarse[-1] < 5e-4
    assert 20.0 < coarse[-1] / fine[-1] < 45.0


def test_energy_decreases_with_damping():
    """Damped, unforced: E(t) is non-increasing at every sample (200 samples over 3 s), it
    actually decays, and the loss matches the integral of v^T D v (1e-6 relative)."""
    p = SOFT.replace(modal_damping=(0.01, 0.02), joint_damping=0.02, motor_damping=1e-4)
    model = ArmModel(p, 2, "paper")
    x0 = _energy_x0(model, 0.1, 4.0)
    dmat = model.damping_matrix()
    nd = model.n_modes + 2

    def aug(t, z):
        x = z[:-1]
        v = x[nd:]
        return np.concatenate([model.rhs(t, x), [v @ dmat @ v]])

    t_eval = np.linspace(0.0, 3.0, 201)
    sol = solve_ivp(aug, (0.0, 3.0), np.append(x0, 0.0), method="DOP853", rtol=1e-10,
                    atol=1e-12, t_eval=t_eval)
    E = np.array([model.energy(y) for y in sol.y[:-1].T])
    assert np.all(np.diff(E) <= 1e-9 * E[0])
    assert E[-1] < 0.9 * E[0]
    np.testing.assert_allclose(E[0] - E, sol.y[-1], rtol=0, atol=1e-6 * E[0])


# --- compiled RHS ---------------------------------------------------------------------
@pytest.mark.parametrize("nonlinearity", NONLINEARITIES)
def test_compiled_rhs_matches_model(nonlinearity):
    """FlexiblePlant(model).rhs (numba kernel) == ArmModel.rhs, per-component relative.
    "paper", "linear", "stiffened_second_order": measured <= 8e-15, asserted 1e-12.
    "stiffened" and "elastica": measured 1.0e-12 and 1.1e-12 (numpy 2.4, numba 0.68; an
    earlier toolchain gave 1.1e-14 for "stiffened"), asserted 1e-11: both solve the
    nonlinear mass matrix (cond(M) ~ 1e3, tests/test_elastica.py) for accelerations of
    ~5e5 that are differences of stiffness terms, and the kernel and the reference order
    that arithmetic differently (the elastica's kernel by Cholesky of the rows of
    Z = R X, its reference by LU of X^T W X)."""
    model = _model(DAMPED3, 3, nonlinearity)
    plant = FlexiblePlant(model)
    rng = np.random.default_rng(11)
    rtol = 1e-11 if nonlinearity in ("elastica", "stiffened") else 1e-12
    for _ in range(30):
        x = _state(model, rng, q_tip=0.05, rate=5.0)
        tau = rng.uniform(-0.2, 0.2)
        np.testing.assert_allclose(plant.rhs(0.3, x, tau), model.rhs(0.3, x, tau),
                                   rtol=rtol, atol=0)


# --- linearisation ------------------------------------------------------------------------
@pytest.mark.parametrize("nonlinearity", NONLINEARITIES)
def test_linearize_matches_finite_differences(nonlinearity):
    """Complex-step A, B vs central differences at a generic (moving, deflected) state.

    Step 1e-5 relative per state: measured FD error <= 5e-9 per nonzero entry, and the
    structural zeros come out exactly zero; asserted 1e-6 relative per entry, with 1e-9 of
    the column's largest entry as the floor for the zeros.
    """
    model = _model(DAMPED, 2, nonlinearity)
    rng = np.random.default_rng(5)
    small = nonlinearity == "stiffened_second_order"
    x = _state(model, rng, q_tip=0.002 if small else 0.05, rate=3.0)
    tm, tj = 0.1, 0.2
    A, B = model.linearize(x, tm, tj)
    ns = x.size
    Afd = np.empty_like(A)
    for j in range(ns):
        h = 1e-5 * max(abs(x[j]), 1e-2)
        e = np.zeros(ns)
        e[j] = h
        Afd[:, j] = (model.rhs(0, x + e, tm, tj) - model.rhs(0, x - e, tm, tj)) / (2 * h)
    floor = 1e-9 * np.abs(A).max(axis=0)
    assert np.all(np.abs(A - Afd) <= 1e-6 * np.abs(A) + floor)
    h = 1e-3
    Bfd = (model.rhs(0, x, tm + h, tj) - model.rhs(0, x, tm - h, tj)) / (2 * h)
    np.testing.assert_allclose(B.ravel(), Bfd, rtol=1e-9, atol=1e-12 * np.abs(Bfd).max())


def test_linearize_at_rest_is_the_second_order_system():
    """At rest, A = [[0, I], [-M^-1 K, -M^-1 D]] and B = [0; M^-1 e_motor] (1e-12)."""
    model = _model(DAMPED3, 3, "paper")
    A, B = model.linearize()
    nd = model.n_modes + 2
    M = model.mass_matrix(model.rest_state())
    Minv = np.linalg.inv(M)
    ref = np.block([[np.zeros((nd, nd)), np.eye(nd)],
                    [-Minv @ model.stiffness_matrix(), -Minv @ model.damping_matrix()]])
    np.testing.assert_allclose(A, ref, rtol=1e-10, atol=1e-12 * np.abs(ref).max())
    np.testing.assert_allclose(B.ravel(), np.concatenate([np.zeros(nd), Minv[:, 0]]),
                               rtol=1e-10, atol=1e-12 * np.abs(Minv).max())
    # undamped eigenvalues = +-i * chain frequencies and a double zero (rigid body)
    und = _model(TABLE_I, 3, "paper")
    ev = np.linalg.eigvals(und.linearize()[0])
    w = np.sort(np.abs(ev.imag))[2::2]
    np.testing.assert_allclose(w, und.chain_frequencies(), rtol=1e-8)
    assert np.abs(ev.real).max() < 1e-6 * np.abs(ev).max()


# --- outputs --------------------------------------------------------------------------------
def test_outputs():
    model = _model(TABLE_I, 3, "paper")
    m = model.modes
    p = TABLE_I
    rng = np.random.default_rng(2)
    xs = np.array([_state(model, rng) for _ in range(7)])
    q = xs[:, 2:5]
    # tip deflection: sum phi_i(L) q_i (scalar and batched)
    np.testing.assert_allclose(model.tip_deflection(xs), q @ m.shape(p.length), rtol=1e-13)
    assert model.tip_deflection(xs[0]) == pytest.approx(q[0] @ m.shape(p.length), rel=1e-13)
    # root strain: (thickness / 2) sum phi_i''(0) q_i
    np.testing.assert_allclose(model.root_strain(xs),
                               0.5 * p.thickness * (q @ m.shape(0.0, 2)), rtol=1e-13)
    # deflection at stations
    st_ = np.array([0.0, 0.2, 0.7])
    np.testing.assert_allclose(model.deflection(xs[0], st_), q[0] @ m.shape(st_), rtol=1e-13,
                               atol=1e-15)
    # tip position: at q = 0, (L cos th, L sin th); in general R(th) (L, u_tip)
    th = np.linspace(-4.0, 4.0, 9)
    x0 = np.zeros((th.size, model.layout.size))
    x0[:, 1] = th
    np.testing.assert_allclose(model.tip_position(x0),
                               np.column_stack([p.length * np.cos(th), p.length * np.sin(th)]),
                               rtol=0, atol=1e-15)
    pos = model.tip_position(xs)
    u = model.tip_deflection(xs)
    np.testing.assert_allclose(np.hypot(pos[:, 0], pos[:, 1]), np.hypot(p.length, u),
                               rtol=1e-13)
    ang = np.arctan2(pos[:, 1], pos[:, 0]) - np.arctan2(u, p.length)
    np.testing.assert_allclose(np.cos(ang), np.cos(xs[:, 1]), atol=1e-12)
    # stiffened: the tip is drawn in by q^T D q / 2 (foreshortening)
    s = _model(TABLE_I, 3, "stiffened")
    D = s.modes.slope_gram
    ax = p.length - 0.5 * np.einsum("ki,ij,kj->k", q, D, q)
    np.testing.assert_allclose(np.hypot(*s.tip_position(xs).T), np.hypot(ax, u), rtol=1e-13)
    # the strain sign: a positive tip deflection in mode 1 bends the root with u'' > 0
    x1 = np.zeros(model.layout.size)
    x1[2] = 0.01
    assert model.tip_deflection(x1) > 0 and model.root_strain(x1) > 0


def test_energy_parts():
    """energy() = T + V with T, V built by hand from the documented formulas."""
    model = _model(DAMPED3, 3, "paper")
    p = model.params
    rng = np.random.default_rng(9)
    x = _state(model, rng)
    thm, thj, q = x[0], x[1], x[2:5]
    dthm, dthj, dq = x[5], x[6], x[7:10]
    Mu = model.modes.displacement_gram
    T = 0.5 * (p.motor_inertia * dthm**2 + (model.I0 + q @ Mu @ q) * dthj**2 + dq @ dq) \
        + dthj * (model.modes.coupling @ dq)
    V = 0.5 * p.gear_stiffness * (thm / p.gear_ratio - thj) ** 2 \
        + 0.5 * (model.modes.omega**2 @ q**2)
    assert model.energy(x) == pytest.approx(T + V, rel=1e-13)
    v = x[5:]
    assert 0.5 * v @ model.mass_matrix(x) @ v == pytest.approx(T, rel=1e-13)


def test_free_chain_keeps_an_unstable_mode_above_the_softening_limit():
    # paper model at 25 rad/s > omega_1 = 19.8 rad/s: the first modal stiffness is negative;
    # the rigid-body mode (not the unstable one) is the one left out
    m = ArmModel(n_modes=2, nonlinearity="paper")
    f = m.chain_frequencies(hub_speed=25.0)
    assert len(f) == 3
    assert f[0] < -1.0  # reported as a negative (imaginary) frequency
    assert f[1] == pytest.approx(m.chain_frequencies()[1], rel=0.02)
