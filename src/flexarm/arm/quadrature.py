r"""Quadrature of the nonlinear links: the ``"stiffened"`` and the ``"elastica"`` models.

The foreshortening kinetic energy and the quartic bending energy of the ``"stiffened"``
model are integrals over the beam of products of mode-shape functions.  This module turns
them into weighted point sums (Gauss-Legendre points of the beam plus the tip), and
compresses those sums into the fewest equivalent points that the compiled kernel needs.

The ``"elastica"`` model's kinetic energy is a double integral over the beam of the
cosine of the difference of two tangent angles (``docs/elastica.md``).  Its quadrature,
:func:`elastica_quadrature`, is a Gauss-Legendre rule with the Legendre spectral
integration matrix (:func:`spectral_integration`) for the nested integral
:math:`\int_0^s`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .modes import ModeSet, gauss_legendre

__all__ = ["MassPoints", "foreshortening_points", "slope_integral", "compressed_points",
           "BendingPoints", "bending_points", "compressed_bending", "spectral_integration",
           "elastica_nodes", "ElasticaQuadrature", "elastica_quadrature"]


@dataclass(frozen=True)
class MassPoints:
    """A discrete mass distribution of the link for the foreshortening model.

    ``x`` (m), ``m`` (kg), ``phi[k] = phi(x_k)`` (n,) and ``D[k] = D(x_k)`` (n, n) with
    ``D(x) = int_0^x phi' phi'^T``.  Gauss-Legendre points of the beam (masses
    rho A w_k) followed by the tip (mass m_p).
    """

    x: np.ndarray
    m: np.ndarray
    phi: np.ndarray
    D: np.ndarray

    @property
    def size(self) -> int:
        return self.m.shape[0]


def slope_integral(modes: ModeSet, xs) -> np.ndarray:
    """D(x) = int_0^x phi'(xi) phi'(xi)^T dxi at each station, shape (len(xs), n, n).

    Nested Gauss-Legendre rule with as many points as the ModeSet's modal integrals
    (96 + 6 ceil(beta_L max)), exact to rounding for these entire functions.
    """
    xs = np.asarray(xs, dtype=float)
    npts = int(96 + 6 * np.ceil(modes.beta_L.max()))
    g, w = gauss_legendre(npts)
    s = 0.5 * xs[:, None] * (g + 1.0)           # (P, npts)
    ws = 0.5 * xs[:, None] * w                  # (P, npts)
    d1 = modes.shape(s, 1)                      # (n, P, npts)
    return np.einsum("ikl,jkl,kl->kij", d1, d1, ws)


def foreshortening_points(modes: ModeSet, n_beam: int | None = None) -> MassPoints:
    """Gauss points of the beam plus the tip, for the ``"stiffened"`` kinetic energy.

    ``n_beam`` defaults to 16 + 4 n: the integrals of products of phi and D that the
    equations need are then exact to rounding (they converge at about 8 + 4 n points;
    ``tests/test_stiffened.py`` checks against the ModeSet's own rule).
    """
    p = modes.params
    L = p.length
    nb = 16 + 4 * modes.n if n_beam is None else int(n_beam)
    g, w = gauss_legendre(nb)
    x = np.append(0.5 * L * (g + 1.0), L)
    m = np.append(0.5 * L * w * p.rho_a, p.tip_mass)
    phi = np.ascontiguousarray(modes.shape(x).T)
    D = np.ascontiguousarray(slope_integral(modes, x))
    # symmetric by construction, and exactly so
    D = 0.5 * (D + D.transpose(0, 2, 1))
    return MassPoints(x, m, phi, D)


@dataclass(frozen=True)
class BendingPoints:
    """Quadrature of the quartic bending energy of ``"stiffened"``.

    ``x`` (m), ``c = EI w_k`` (N m^3: Gauss-Legendre weights of the beam times EI),
    ``d1[k] = phi'(x_k)`` and ``d2[k] = phi''(x_k)``, each (n,).  Then
    V_4 = 1/2 sum_k c_k (d2_k.q)^2 (d1_k.q)^2 = 1/2 int EI u''^2 u'^2 dx.
    """

    x: np.ndarray
    c: np.ndarray
    d1: np.ndarray
    d2: np.ndarray

    @property
    def size(self) -> int:
        return self.c.shape[0]


def bending_points(modes: ModeSet, n_beam: int | None = None) -> BendingPoints:
    """Gauss-Legendre points of the beam for V_4 = 1/2 int EI u''^2 u'^2 dx.

    ``n_beam`` defaults to 16 + 4 n, the beam points of :func:`foreshortening_points`: the
    integrand is a product of four entire mode-shape derivatives (as are the products of
    phi and D of the kinetic energy), and the rule is exact to rounding from about 8 + 4 n
    points on (``tests/test_stiffened.py`` checks against the ModeSet's own rule).
    """
    p = modes.params
    L = p.length
    nb = 16 + 4 * modes.n if n_beam is None else int(n_beam)
    g, w = gauss_legendre(nb)
    x = 0.5 * L * (g + 1.0)
    c = 0.5 * L * w * p.bending_stiffness
    d1 = np.ascontiguousarray(modes.shape(x, 1).T)
    d2 = np.ascontiguousarray(modes.shape(x, 2).T)
    return BendingPoints(x, c, d1, d2)


def compressed_bending(bp: BendingPoints, tol: float = 1e-14):
    """V_4 as a sum of r = n(n+1)/2 squared quadratic forms, or None.

    V_4 = 1/2 sum_k c_k (q^T G_k q)^2 with G_k = sym(phi''_k phi'_k^T).  With
    e = (q_i q_j)_{i <= j} and g_k the matching coefficients of G_k (off-diagonal ones
    doubled), q^T G_k q = g_k.e and V_4 = 1/2 e^T Y e, Y = sum c_k g_k g_k^T, a Gram matrix
    (positive semidefinite).  Equilibrated, Y = diag(d) U diag(lambda) U^T diag(d), so
    V_4 = 1/2 sum_j (q^T S_j q)^2 with S_j the symmetric matrix of the coefficients
    sqrt(lambda_j) d * u_j.  The gradient is sum_j 2 (q^T S_j q) S_j q.

    Returns S, shape (r', n, n) with r' <= r (eigenvalues at rounding level, of either
    sign, are dropped), or None when that would not save points or does not reproduce the
    equilibrated Y to ``tol``.
    """
    n = bp.d1.shape[1]
    r = n * (n + 1) // 2
    if r >= bp.size:
        return None
    iu, ju = np.triu_indices(n)
    g = bp.d2[:, iu] * bp.d1[:, ju] + bp.d2[:, ju] * bp.d1[:, iu]   # (Q, r)
    g[:, iu == ju] *= 0.5
    Y = (g * bp.c[:, None]).T @ g
    sc = np.sqrt(np.diag(Y))
    if not np.all(sc > 0):
        return None
    lam, U = np.linalg.eigh(Y / np.outer(sc, sc))
    keep = lam > 1e-15 * lam.max()
    lam, U = lam[keep], U[:, keep]
    v = U * np.sqrt(lam) * sc[:, None]                 # column j: coefficients of S_j
    if np.abs((v @ v.T - Y) / np.outer(sc, sc)).max() > tol:
        return None
    S = np.zeros((lam.size, n, n))
    off = iu != ju
    S[:, iu, ju] = v.T
    S[:, ju[off], iu[off]] = v.T[:, off]
    S[:, iu[off], ju[off]] *= 0.5
    S[:, ju[off], iu[off]] *= 0.5
    return S


def compressed_points(pts: MassPoints, tol: float = 1e-14):
    """An equivalent set of n(n+1)/2 'virtual points' for the compiled kernel, or None.

    The compiled RHS of ``"stiffened"`` takes the parts of M and of the velocity forces
    that are quadratic in (x, phi) from the modal constants (I0, h, C, identity) and needs
    from the points only the two sums sum m_k (D_k ox D_k) and sum m_k (phi_k ox D_k).  Any
    set of points (weights s_j, values D~_j, phi~_j) with the same two sums gives the same
    equations.  With d the upper triangle of D (r = n(n+1)/2 entries),
    Y = sum m d d^T = U diag(lambda) U^T (after equilibration) and B = sum m phi d^T, the
    points d~_j = sqrt|lambda_j| u_j, phi~_j = s_j B u_j / sqrt|lambda_j| with weights
    s_j = sign(lambda_j) reproduce both: Y by construction, B because U is orthogonal.  (Y
    is numerically singular from n = 5 on, its smallest eigenvalues rounding noise of
    either sign, hence the signs; phi~ stays bounded since |B u|^2 <= |lambda| sum m |phi|^2.)
    For n = 2 that is 3 points instead of 25.

    Returns (s, phi~, D~), or None when it would not save points or does not reproduce
    the two sums to ``tol`` relative.
    """
    P = pts.size
    n = pts.phi.shape[1]
    r = n * (n + 1) // 2
    if r >= P:
        return None
    iu, ju = np.triu_indices(n)
    d = pts.D[:, iu, ju]                               # (P, r)
    Y = (d * pts.m[:, None]).T @ d                     # sum m d d^T
    B = (pts.phi * pts.m[:, None]).T @ d               # sum m phi d^T, (n, r)
    sc = np.sqrt(np.diag(Y))
    if not np.all(sc > 0):
        return None
    lam, U = np.linalg.eigh(Y / np.outer(sc, sc))      # equilibrated: unit diagonal
    keep = np.abs(lam) > 1e-300
    lam, U = lam[keep], U[:, keep]
    sgn = np.where(lam > 0, 1.0, -1.0)
    root = np.sqrt(np.abs(lam))
    dt = U * root * sc[:, None]                        # column j: d~_j
    phit = (B / sc) @ U / root * sgn                   # column j: phi~_j
    if (np.abs((dt * sgn) @ dt.T - Y).max() > tol * np.abs(Y).max()
            or np.abs((phit * sgn) @ dt.T - B).max() > tol * np.abs(B).max()):
        return None
    Dv = np.zeros((lam.size, n, n))
    Dv[:, iu, ju] = dt.T
    Dv[:, ju, iu] = dt.T
    return sgn, np.ascontiguousarray(phit.T), Dv



# --- the "elastica" link -----------------------------------------------------------------
def spectral_integration(nq: int, length: float):
    r"""Gauss-Legendre nodes and weights on [0, L] and the spectral integration matrix S.

    :math:`(Sf)_i \approx \int_0^{s_i} f(s)\,ds` from the values :math:`f_j = f(s_j)`:
    f is interpolated at the nodes in :math:`P_0..P_{nq-1}` (the Legendre coefficients
    :math:`c_k = \tfrac{2k+1}{2}\sum_j w_j P_k(\xi_j) f_j`, exact by Gauss for that
    degree) and the interpolant integrated, with
    :math:`\int_{-1}^{\xi} P_k = (P_{k+1} - P_{k-1}) / (2k + 1)`.  Exact for polynomials
    of degree < nq; for the entire integrands of the elastica (cos and sin of a sum of
    mode slopes) it converges exponentially.  The geometrically exact oracle of the tests
    uses the same construction.

    Returns (s, w, S): nodes (nq,), weights (nq,) and S (nq, nq).
    """
    g, wg = np.polynomial.legendre.leggauss(nq)
    P = np.polynomial.legendre.legvander(g, nq)          # P_0..P_nq at the nodes
    Wint = np.empty((nq, nq))                            # int_{-1}^{xi_i} P_k
    Wint[:, 0] = g + 1.0
    for k in range(1, nq):
        Wint[:, k] = (P[:, k + 1] - P[:, k - 1]) / (2 * k + 1)
    coef = (P[:, :nq] * wg[:, None]).T * ((2 * np.arange(nq) + 1) / 2.0)[:, None]
    half = 0.5 * length
    return half * (g + 1.0), half * wg, half * Wint @ coef


def elastica_nodes(n: int) -> int:
    """Gauss nodes of the beam for the ``"elastica"`` link with n modes: 4 + 4 n.

    The fewest nodes, in steps of one per quarter mode, for which the mass matrix and the
    velocity forces agree with an 80-node rule to 1e-10 of their largest entry at 30 % of
    L of tip deflection with random rates, for n = 1..8 (``tests/test_elastica.py``;
    4 + 3 n misses by 3e-9 to 2e-7).  The cost is O(nq^2 n) per evaluation, so every node
    counts.
    """
    return 4 + 4 * n


@dataclass(frozen=True)
class ElasticaQuadrature:
    r"""The constant arrays of the discretised ``"elastica"`` link.

    ``s`` (nq,) nodes on [0, L] and ``w`` (nq,) weights (:func:`spectral_integration`);
    ``S`` (nq, nq) the spectral integration matrix; ``W`` (nq, nq) the mass kernel
    :math:`\mathcal W = \rho A\,S^T\mathrm{diag}(w)S + m_p\,ww^T` (symmetric positive
    definite: the masses of the nodes, whose positions are the rows of S, then the tip,
    whose row is w); ``P`` (nq, n+1) the rows :math:`(1, \phi'(s_j))` (the rate of turn
    of the tangent at node j is :math:`P_j\cdot\dot g`); ``dM`` (n+1, n+1) the constant
    correction :math:`M_{lin} - P^T\mathcal W P`, with :math:`M_{lin} = [[I_0, h^T], [h,
    I]]` the exact modal constants, so that :math:`M(0) = M_{lin}` for any nq.
    """

    s: np.ndarray
    w: np.ndarray
    S: np.ndarray
    W: np.ndarray
    P: np.ndarray
    dM: np.ndarray

    @property
    def size(self) -> int:
        return self.s.shape[0]

    @property
    def slopes(self) -> np.ndarray:
        """phi'(s_j), (nq, n): the tangent angle at the nodes is ``slopes @ q``."""
        return self.P[:, 1:]


def elastica_quadrature(modes: ModeSet, nq: int | None = None) -> ElasticaQuadrature:
    """The quadrature of the ``"elastica"`` link for these modes (nq defaults to
    :func:`elastica_nodes`)."""
    p = modes.params
    n = modes.n
    nq = elastica_nodes(n) if nq is None else int(nq)
    s, w, S = spectral_integration(nq, p.length)
    W = p.rho_a * (S.T * w) @ S + p.tip_mass * np.outer(w, w)
    W = 0.5 * (W + W.T)
    P = np.ones((nq, n + 1))
    P[:, 1:] = modes.shape(s, 1).T
    M_lin = np.eye(n + 1)
    M_lin[1:, 1:] = modes.modal_mass
    M_lin[0, 0] = p.hub_inertia_rigid
    M_lin[0, 1:] = M_lin[1:, 0] = modes.coupling
    dM = M_lin - P.T @ W @ P
    dM = 0.5 * (dM + dM.T)
    return ElasticaQuadrature(s, w, S, W, np.ascontiguousarray(P), dM)
