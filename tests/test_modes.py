"""Clamped-mass assumed modes: frequency equation, FE cross-check, orthonormality, BCs."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from fe_beam import clamped_frequencies
from flexarm import TABLE_I, clamped_mass_modes, frequency_function

BEAM_MASS = TABLE_I.beam_mass


@functools.lru_cache(maxsize=8)
def _modes(params, n):
    """Mode sets shared between tests (root finding for 30 modes takes ~1 s)."""
    return clamped_mass_modes(params, n)


def classical(lam, alpha, beta=0.0):
    """Classical frequency function of the clamped beam with tip mass / rotary inertia.

    alpha = m_p/(rho A L), beta = J_p/(rho A L^3) (Laura et al. 1974; beta = 0 is the form of
    NOTES section 2).  Overflows for large lam: only used for lam < 15.
    """
    c, s, ch, sh = np.cos(lam), np.sin(lam), np.cosh(lam), np.sinh(lam)
    return (1.0 + c * ch + alpha * lam * (c * sh - s * ch) - beta * lam**3 * (ch * s + sh * c)
            + alpha * beta * lam**4 * (1.0 - c * ch))


def _classical_roots(alpha, beta, lam_max=12.0):
    grid = np.linspace(0.05, lam_max, 6000)
    f = classical(grid, alpha, beta)
    idx = np.nonzero(np.sign(f[:-1]) != np.sign(f[1:]))[0]
    return np.array([brentq(classical, grid[i], grid[i + 1], args=(alpha, beta), xtol=1e-14)
                     for i in idx])


# --- frequency equation -----------------------------------------------------------------
# Published values are rounded to 5 decimals, so |computed - published| < 1e-5 (half an
# ulp of the 5th decimal would be 5e-6; 1e-5 leaves room for the published rounding).
@pytest.mark.parametrize("tip_mass, published", [
    (0.0, [1.87510, 4.69409, 7.85476]),          # cantilever
    (BEAM_MASS, [1.24792]),                        # alpha = 1
    (TABLE_I.tip_mass, [1.27960]),                 # Table I, alpha = 0.8818
])
def test_published_beta_l(tip_mass, published):
    m = clamped_mass_modes(TABLE_I.replace(tip_mass=tip_mass), len(published))
    assert np.all(np.abs(m.beta_L - np.array(published)) < 1e-5), m.beta_L


def test_table_i_first_frequency():
    # NOTES section 2: omega_1 = 19.79 rad/s, k_1 = omega_1^2 = 391.5 (section 4)
    m = clamped_mass_modes(TABLE_I, 2)
    assert abs(m.omega[0] - 19.79) < 5e-3
    assert abs(m.omega[0] ** 2 - 391.5) < 0.05
    assert np.allclose(m.omega, m.beta_L**2 / TABLE_I.length**2
                       * np.sqrt(TABLE_I.bending_stiffness / TABLE_I.rho_a), rtol=1e-14)


@pytest.mark.parametrize("alpha, beta", [(0.0, 0.0), (1.0, 0.0), (0.8818, 0.0), (5.0, 0.0),
                                         (0.8818, 0.02), (0.0, 0.05), (3.0, 0.3)])
def test_frequency_function_matches_classical(alpha, beta):
    """Same sign everywhere (the scaled form is the classical one times a positive factor)
    and the same roots, for lam < 12 where the classical form is still accurate."""
    lam = np.linspace(0.05, 12.0, 1500)
    ratio = classical(lam, alpha, beta) / np.array(
        [frequency_function(v, alpha, beta) for v in lam])
    assert np.all(ratio > 0.0), (ratio.min(), ratio.max())
    roots = _classical_roots(alpha, beta)
    # the classical form is ill-conditioned only through cosh(12) ~ 8e4: roots to 1e-10
    for r in roots:
        assert abs(frequency_function(r, alpha, beta)) < 1e-9
    p = TABLE_I.replace(tip_mass=alpha * BEAM_MASS, tip_inertia=beta * BEAM_MASS
                        * TABLE_I.length**2)
    m = clamped_mass_modes(p, len(roots))
    np.testing.assert_allclose(m.beta_L, roots, rtol=1e-10, atol=0)


def test_frequency_function_finite_at_large_lambda():
    # the bounded basis keeps the determinant O(1) where cosh overflows
    vals = [frequency_function(v, 0.8818) for v in np.linspace(100.0, 800.0, 50)]
    assert np.all(np.isfinite(vals)) and max(map(abs, vals)) < 10.0


# --- finite-element oracle --------------------------------------------------------------
@pytest.mark.parametrize("tip_mass, tip_inertia", [(0.2, 0.0), (0.0, 0.0), (0.2, 3e-4),
                                                   (2.0, 0.0)])
def test_against_finite_elements(tip_mass, tip_inertia):
    """Frequencies of 60 Hermite elements vs flexarm's roots, first 4 modes.

    The brief asks 0.1 %; measured agreement is ~1e-8 (mode 1) to ~8e-7 (mode 4), the
    FE discretisation error (h^4) and eigh's round-off floor (~1e-8 on the lowest mode).
    Asserted at 1e-5, far inside 0.1 %.
    """
    p = TABLE_I.replace(tip_mass=tip_mass, tip_inertia=tip_inertia)
    fe = clamped_frequencies(p.length, p.bending_stiffness, p.rho_a, tip_mass, tip_inertia,
                             n_el=60)[:4]
    m = clamped_mass_modes(p, 4)
    np.testing.assert_allclose(m.omega, fe, rtol=1e-5)


# --- orthonormality ---------------------------------------------------------------------
def _independent_grams(m, npts=400):
    """Mass and stiffness Grams from the mode shapes on a separate 400-point grid."""
    p = m.params
    g, w = np.polynomial.legendre.leggauss(npts)
    x = 0.5 * p.length * (g + 1.0)
    w = 0.5 * p.length * w
    phi = m.shape(x)
    d2 = m.shape(x, 2)
    tip = m.shape(p.length)
    slope = m.shape(p.length, 1)
    M = (p.rho_a * (phi * w) @ phi.T + p.tip_mass * np.outer(tip, tip)
         + p.tip_inertia * np.outer(slope, slope))
    K = p.bending_stiffness * (d2 * w) @ d2.T
    return M, K


def _assert_orthonormal(m, tol):
    n = m.n
    wmax2 = m.omega.max() ** 2
    assert np.all(np.isfinite(m.coeffs))
    assert np.abs(m.mass_matrix - np.eye(n)).max() < tol
    assert np.abs(m.stiffness_matrix - np.diag(m.omega**2)).max() < tol * wmax2
    M, K = _independent_grams(m)
    assert np.abs(M - np.eye(n)).max() < tol
    assert np.abs(K - np.diag(m.omega**2)).max() < tol * wmax2


# measured: mass and stiffness Grams are identity / diag(omega^2) to ~1e-13 at n = 12..30
@pytest.mark.parametrize("tip_mass, tip_inertia", [(0.2, 0.0), (0.0, 0.0), (0.2, 3e-4),
                                                   (0.0, 1e-3)])
def test_orthonormal_12_modes(tip_mass, tip_inertia):
    m = clamped_mass_modes(TABLE_I.replace(tip_mass=tip_mass, tip_inertia=tip_inertia), 12)
    _assert_orthonormal(m, 1e-10)


def test_high_modes_stay_finite():
    # lambda_30 ~ 92: cosh would be 1e39; the bounded basis keeps everything O(1)
    m = _modes(TABLE_I, 30)
    assert m.beta_L[-1] > 85.0
    _assert_orthonormal(m, 1e-8)
    x = np.linspace(0.0, TABLE_I.length, 301)
    assert np.all(np.isfinite(m.shape(x, 3)))


def test_roots_asymptotic():
    """High modes: with a tip mass the tip acts as a pin, tan(lam) = tanh(lam), so
    lam_i -> (4 i - 3) pi / 4 (1-based i); the gap closes like 1 / (alpha lam).  Without a
    tip mass the roots tend to the cantilever's (2 i - 1) pi / 2 (gap ~ e^-lam)."""
    m = _modes(TABLE_I, 30)
    i = np.arange(1, 31)
    gap = np.abs(m.beta_L - (4 * i - 3) * np.pi / 4)
    assert gap[-1] < 1.0 / (TABLE_I.mass_ratio * m.beta_L[-1])
    assert np.all(np.diff(gap[5:]) < 0)  # closing monotonically
    c = clamped_mass_modes(TABLE_I.replace(tip_mass=0.0), 20)
    gap = np.abs(c.beta_L - (2 * i[:20] - 1) * np.pi / 2)
    assert np.all(gap[1:] < 3.0 * np.exp(-c.beta_L[1:]) + 1e-13)


# --- boundary conditions ----------------------------------------------------------------
@pytest.mark.parametrize("tip_mass, tip_inertia", [(0.2, 0.0), (0.0, 0.0), (0.2, 3e-4),
                                                   (1.5, 2e-3)])
def test_boundary_conditions(tip_mass, tip_inertia):
    """phi(0) = phi'(0) = 0, EI phi''(L) = J_p w^2 phi'(L), EI phi'''(L) = -m_p w^2 phi(L).

    Residuals relative to the size of the terms, EI beta^k max|phi| for the k-th
    derivative: measured < 1e-12; asserted 1e-9.
    """
    p = TABLE_I.replace(tip_mass=tip_mass, tip_inertia=tip_inertia)
    m = clamped_mass_modes(p, 8)
    L, EI = p.length, p.bending_stiffness
    x = np.linspace(0.0, L, 2001)
    amp = np.abs(m.shape(x)).max(axis=1)
    beta = m.beta_L / L
    w2 = m.omega**2
    d = [m.shape(0.0, k) for k in range(2)]
    dl = [m.shape(L, k) for k in range(4)]
    assert np.all(np.abs(d[0]) < 1e-9 * amp)
    assert np.all(np.abs(d[1]) < 1e-9 * beta * amp)
    moment = EI * dl[2] - tip_inertia * w2 * dl[1]
    shear = EI * dl[3] + tip_mass * w2 * dl[0]
    assert np.all(np.abs(moment) < 1e-9 * EI * beta**2 * amp)
    assert np.all(np.abs(shear) < 1e-9 * EI * beta**3 * amp)
    # the field equation EI phi'''' = rho A omega^2 phi, at interior points
    d4 = m.shape(x, 4)
    resid = EI * d4 - p.rho_a * w2[:, None] * m.shape(x)
    assert np.all(np.abs(resid).max(axis=1) < 1e-9 * EI * beta**4 * amp)
    # sign convention: the tip moves positively
    assert np.all(m.tip > 0.0)


def test_geometric_integrals():
    """h_i, M_u, D and G from the shapes on an independent grid (1e-12 relative)."""
    p = TABLE_I.replace(tip_inertia=3e-4)
    m = clamped_mass_modes(p, 4)
    L = p.length
    g, w = np.polynomial.legendre.leggauss(300)
    x = 0.5 * L * (g + 1.0)
    w = 0.5 * L * w
    phi, d1 = m.shape(x), m.shape(x, 1)
    h = p.rho_a * (phi * x) @ w + p.tip_mass * L * m.tip + p.tip_inertia * m.tip_slope
    Mu = p.rho_a * (phi * w) @ phi.T + p.tip_mass * np.outer(m.tip, m.tip)
    D = (d1 * w) @ d1.T
    G = (d1 * w * (p.rho_a * (L**2 - x**2) / 2 + p.tip_mass * L)) @ d1.T
    np.testing.assert_allclose(m.coupling, h, rtol=1e-12)
    np.testing.assert_allclose(m.displacement_gram, Mu, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(m.slope_gram, D, rtol=1e-12, atol=1e-12 * np.abs(D).max())
    np.testing.assert_allclose(m.geometric_stiffness, G, rtol=1e-12,
                               atol=1e-12 * np.abs(G).max())
    # completeness: sum h_i^2 -> I0 - J_J (the modes carry all of the beam+payload inertia)
    many = clamped_mass_modes(p, 40)
    assert many.coupling @ many.coupling < p.hub_inertia_rigid - p.joint_inertia
    assert (many.coupling @ many.coupling
            == pytest.approx(p.hub_inertia_rigid - p.joint_inertia, rel=1e-4))


# --- property-based -----------------------------------------------------------------------
# clamped-pinned roots: tan(l) = tanh(l) -> ~ (4 i + 1) pi / 4; they bound the
# clamped-mass roots from below (shifted one index), the cantilever roots from above.
CANTILEVER = clamped_mass_modes(TABLE_I.replace(tip_mass=0.0), 7).beta_L
PINNED = np.array([brentq(lambda v: np.tan(v) - np.tanh(v), (4 * i + 1) * np.pi / 4 - 0.3,
                          (4 * i + 1) * np.pi / 4 + 0.1) for i in range(1, 7)])


@settings(max_examples=30, deadline=None)
@given(ratio=st.floats(0.0, 10.0), n=st.integers(1, 6))
def test_random_tip_mass(ratio, n):
    m = clamped_mass_modes(TABLE_I.replace(tip_mass=ratio * BEAM_MASS), n)
    lam = m.beta_L
    assert lam.shape == (n,)
    assert np.all(np.diff(lam) > 0.5)  # increasing, consecutive roots ~ pi apart
    # a tip mass lowers every root below the cantilever's and above the clamped-pinned
    # root of the previous index: no root was skipped or duplicated
    assert np.all(lam <= CANTILEVER[:n] + 1e-12)
    assert np.all(lam[1:] > PINNED[:n - 1])
    assert np.all(np.abs([frequency_function(v, m.params.mass_ratio) for v in lam]) < 1e-10)
    _assert_orthonormal(m, 1e-10)
