"""Quadrature of the ``"stiffened"`` link: its mass points and its bending points.

The foreshortening kinetic energy and the quartic bending energy of the ``"stiffened"``
model are integrals over the beam of products of mode-shape functions.  This module turns
them into weighted point sums (Gauss-Legendre points of the beam plus the tip), and
compresses those sums into the fewest equivalent points that the compiled kernel needs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .modes import ModeSet, gauss_legendre

__all__ = ["MassPoints", "foreshortening_points", "slope_integral", "compressed_points",
           "BendingPoints", "bending_points", "compressed_bending"]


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

