r"""Assumed modes of the link: a beam clamped at the hub with a payload at the tip.

The deflection is measured in the hub-fixed frame (paper eq. 2), so the admissible
functions are the eigenfunctions of the *clamped-mass* beam

.. math::

    w(0) = w'(0) = 0, \qquad EI\,w''(L) = J_p\,\omega^2 w'(L), \qquad
    EI\,w'''(L) = -m_p\,\omega^2 w(L).

With :math:`\lambda = \beta L`, :math:`\alpha = m_p/(\rho A L)` and :math:`J_p = 0` the
frequency equation is the classical

.. math::

    1 + \cos\lambda\cosh\lambda
      + \alpha\lambda(\cos\lambda\sinh\lambda - \sin\lambda\cosh\lambda) = 0 .

Numerics.  The textbook form :math:`\cosh\beta x - \cos\beta x - \sigma(\sinh\beta x -
\sin\beta x)` cancels catastrophically once :math:`\lambda \gtrsim 15` (two numbers of size
:math:`e^{\lambda}` subtract to something of size 1).  Here the shape is written in the
bounded basis :math:`\{e^{-\beta x},\; e^{\beta(x-L)},\; \cos\beta x,\; \sin\beta x\}`,
whose members never exceed 1 on :math:`[0, L]`.  The four boundary conditions become a
4x4 matrix with O(1) entries; its determinant is the frequency function (same roots,
no overflow) and its null vector is the mode.  Modal integrals use Gauss-Legendre
quadrature, exact to rounding for these entire functions.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache, cached_property, lru_cache

import numpy as np
from scipy.optimize import brentq

from ..errors import ConfigError
from .parameters import ArmParameters

__all__ = ["ModeSet", "clamped_mass_modes", "pinned_modes", "frequency_function",
           "MAX_MODES"]

MAX_MODES = 40


def _basis(lam: float, xi: np.ndarray, d: int) -> np.ndarray:
    """d-th derivative w.r.t. xi = x/L of the four bounded basis functions.

    Returns an array of shape (4,) + xi.shape.
    """
    e1 = np.exp(-lam * xi)
    e2 = np.exp(lam * (xi - 1.0))
    c = np.cos(lam * xi)
    s = np.sin(lam * xi)
    lp = lam**d
    # derivatives cycle: e^{-lx}: (-l)^d ; e^{l(x-1)}: l^d ; cos, sin rotate.
    cs = [(c, s), (-s, c), (-c, -s), (s, -c)][d % 4]
    return np.stack([(-1.0) ** d * lp * e1, lp * e2, lp * cs[0], lp * cs[1]])


def _bc_matrices(lams, a: float, b: float) -> np.ndarray:
    """Boundary-condition matrices of the clamped (hub) - mass/inertia (tip) beam.

    Rows: w(0)=0, w'(0)=0, W'' - b lam^3 W' = 0, W''' + a lam W = 0 at xi = 1, with
    a = m_p/(rho A L) and b = J_p/(rho A L^3).  Rows are scaled to O(1).  ``lams`` is an
    array; the result has shape (len(lams), 4, 4).
    """
    lam = np.asarray(lams, dtype=float)
    r0 = _basis(lam, 0.0, 0)
    r1 = _basis(lam, 0.0, 1) / lam
    w1 = _basis(lam, 1.0, 0)
    d1 = _basis(lam, 1.0, 1) / lam
    d2 = _basis(lam, 1.0, 2) / lam**2
    d3 = _basis(lam, 1.0, 3) / lam**3
    # In xi: W_xixixi = -a lam^4 W and W_xixi = b lam^4 W_xi; d_k holds W^(k) / lam^k.
    r2 = (d2 - b * lam**3 * d1) / (1.0 + b * lam**3)
    r3 = (d3 + a * lam * w1) / (1.0 + a * lam)
    return np.moveaxis(np.stack([r0, r1, r2, r3]), -1, 0)


def _bc_matrix(lam: float, a: float, b: float) -> np.ndarray:
    return _bc_matrices(np.array([lam]), a, b)[0]


def frequency_function(lam: float, mass_ratio: float, inertia_ratio: float = 0.0) -> float:
    """Scaled frequency function of the clamped-mass beam; its roots are beta*L.

    It has the same roots as the classical frequency equation but stays O(1) for any
    ``lam`` (no cosh overflow).  ``inertia_ratio`` is J_p / (rho A L^3).
    """
    return float(np.linalg.det(_bc_matrix(lam, mass_ratio, inertia_ratio)))


def _find_roots(func, n: int, lam_min: float = 1e-2, step: float = 0.02,
                batch=None) -> np.ndarray:
    """First n sign changes of func on a grid of ``step``, refined by brentq.

    ``batch(lams)`` evaluates func on an array at once (the scan is most of the cost).
    """
    roots = []
    chunk = 256
    lo = lam_min
    while len(roots) < n:
        grid = lo + step * np.arange(chunk + 1)
        f = batch(grid) if batch is not None else np.array([func(v) for v in grid])
        for k in range(chunk):
            if len(roots) == n:
                break
            if f[k] == 0.0:
                roots.append(grid[k])
            elif f[k] * f[k + 1] < 0.0:
                roots.append(brentq(func, grid[k], grid[k + 1], xtol=1e-14, rtol=1e-15,
                                    maxiter=200))
        lo = grid[-1]
        if lo > 20.0 * (n + 2) * np.pi:  # pragma: no cover - cannot happen for valid input
            raise RuntimeError("frequency equation: roots not found")
    return np.array(roots)


@dataclass(frozen=True)
class ModeSet:
    """Mass-normalised assumed modes of the link and their modal integrals.

    Attributes
    ----------
    beta_L : ndarray, shape (n,)
        Roots lambda_i = beta_i L of the frequency equation.
    omega : ndarray, shape (n,)
        Natural frequencies of the clamped beam, rad/s, omega_i = beta_i^2 sqrt(EI/rho A).
    coeffs : ndarray, shape (n, 4)
        Coefficients of each mode in the bounded basis (already mass-normalised).
    family : str
        ``"clamped"`` (hub clamped, the paper's equations) or ``"pinned"``.

    The normalisation is
    ``int rho A phi_i phi_j dx + m_p phi_i(L) phi_j(L) + J_p phi_i'(L) phi_j'(L) = delta_ij``,
    and then ``int EI phi_i'' phi_j'' dx = omega_i^2 delta_ij``.
    """

    params: ArmParameters
    beta_L: np.ndarray
    omega: np.ndarray
    coeffs: np.ndarray
    family: str = "clamped"
    #: the payload whose modes these are, when it is not ``params``'s
    #: (:meth:`with_payload`): (tip_mass, tip_inertia); None for the arm's own modes
    basis_payload: tuple | None = None

    @property
    def n(self) -> int:
        return len(self.beta_L)

    @property
    def freq_hz(self) -> np.ndarray:
        return self.omega / (2.0 * np.pi)

    def shape(self, x, derivative: int = 0) -> np.ndarray:
        """phi_i^(d)(x) for every mode, shape (n,) + shape(x); x in metres."""
        x = np.asarray(x, dtype=float)
        L = self.params.length
        xi = x / L
        out = np.empty((self.n,) + x.shape)
        for i, lam in enumerate(self.beta_L):
            out[i] = np.tensordot(self.coeffs[i], _basis(lam, xi, derivative), axes=1)
            out[i] /= L**derivative  # _basis differentiates w.r.t. xi = x / L
        return out

    # --- modal integrals ------------------------------------------------------------
    @cached_property
    def _quad(self):
        L = self.params.length
        npts = int(96 + 6 * np.ceil(self.beta_L.max()))
        g, w = gauss_legendre(npts)
        return 0.5 * L * (g + 1.0), 0.5 * L * w

    def integrate(self, f) -> float | np.ndarray:
        """Gauss-Legendre integral over [0, L] of an array sampled at ``quadrature_points``."""
        _, w = self._quad
        return np.asarray(f) @ w

    @property
    def quadrature_points(self) -> np.ndarray:
        return self._quad[0]

    def _gram(self, d: int, weight=None) -> np.ndarray:
        x, w = self._quad
        p = self.shape(x, d)
        ww = w if weight is None else w * weight
        return (p * ww) @ p.T

    @cached_property
    def tip(self) -> np.ndarray:
        """phi_i(L)."""
        return self.shape(self.params.length, 0)

    @cached_property
    def tip_slope(self) -> np.ndarray:
        """phi_i'(L)."""
        return self.shape(self.params.length, 1)

    @cached_property
    def root_curvature(self) -> np.ndarray:
        """phi_i''(0); the root strain at the surface is (h/2) sum_i phi_i''(0) q_i."""
        return self.shape(0.0, 2)

    @cached_property
    def mass_matrix(self) -> np.ndarray:
        """Generalised modal mass incl. payload and payload inertia (identity by construction)."""
        p = self.params
        return (p.rho_a * self._gram(0) + p.tip_mass * np.outer(self.tip, self.tip)
                + p.tip_inertia * np.outer(self.tip_slope, self.tip_slope))

    @cached_property
    def modal_mass(self) -> np.ndarray:
        """The modal mass the equations use: the identity for the arm's own modes (exactly,
        by their normalisation), :attr:`mass_matrix` for another payload's
        (:meth:`with_payload`)."""
        if self.basis_payload is None:
            return np.eye(self.n)
        return self.mass_matrix

    def with_payload(self, tip_mass: float, tip_inertia: float | None = None) -> ModeSet:
        """These shapes on the arm with another payload: a Ritz basis whose modal mass is
        no longer the identity but whose bending stiffness stays diag(omega^2)
        (int EI phi_i'' phi_j'' does not involve the payload).  A payload caught during a
        run keeps the run's coordinates so (:mod:`flexarm.arm.capture`)."""
        p = self.params
        new = p.replace(tip_mass=float(tip_mass),
                        tip_inertia=p.tip_inertia if tip_inertia is None else float(tip_inertia))
        own = self.basis_payload or (p.tip_mass, p.tip_inertia)
        return ModeSet(new, self.beta_L, self.omega, self.coeffs, self.family,
                       None if own == (new.tip_mass, new.tip_inertia) else own)

    @cached_property
    def displacement_gram(self) -> np.ndarray:
        r"""M_u = int rho A phi phi^T dx + m_p phi(L) phi(L)^T: the u^2 term of |r'|^2."""
        p = self.params
        return p.rho_a * self._gram(0) + p.tip_mass * np.outer(self.tip, self.tip)

    @cached_property
    def stiffness_matrix(self) -> np.ndarray:
        """int EI phi_i'' phi_j'' dx (= diag(omega^2) for the clamped family)."""
        return self.params.bending_stiffness * self._gram(2)

    @cached_property
    def slope_gram(self) -> np.ndarray:
        """D = int phi' phi'^T dx; the tip foreshortens by q^T D q / 2."""
        return self._gram(1)

    @cached_property
    def geometric_stiffness(self) -> np.ndarray:
        r"""G_ij = int (rho A (L^2 - x^2)/2 + m_p L) phi_i' phi_j' dx.

        The centrifugal axial load at x is N(x) = Omega^2 [rho A (L^2 - x^2)/2 + m_p L];
        G is the geometric stiffness per unit Omega^2 (Kane, Ryan & Banerjee 1987).
        """
        p = self.params
        x, _ = self._quad
        weight = p.rho_a * (p.length**2 - x**2) / 2.0 + p.tip_mass * p.length
        return self._gram(1, weight)

    @cached_property
    def coupling(self) -> np.ndarray:
        """h_i = int rho A x phi_i dx + m_p L phi_i(L) + J_p phi_i'(L): hub-mode coupling."""
        p = self.params
        x, w = self._quad
        return (p.rho_a * (self.shape(x) * x) @ w + p.tip_mass * p.length * self.tip
                + p.tip_inertia * self.tip_slope)


@cache
def gauss_legendre(npts: int):
    """Gauss-Legendre nodes and weights on [-1, 1], computed once per order (read-only)."""
    g, w = np.polynomial.legendre.leggauss(npts)
    g.setflags(write=False)
    w.setflags(write=False)
    return g, w


def _check_n(n_modes) -> int:
    if isinstance(n_modes, bool) or not isinstance(n_modes, int | np.integer):
        raise ConfigError(f"model.n_modes = {n_modes!r} is not a whole number; "
                          f"allowed 1 to {MAX_MODES}")
    if not 1 <= int(n_modes) <= MAX_MODES:
        raise ConfigError(f"model.n_modes = {n_modes} is out of range: allowed 1 to {MAX_MODES}")
    return int(n_modes)


def _build(params: ArmParameters, lam: np.ndarray, mat, family: str) -> ModeSet:
    coeffs = np.empty((len(lam), 4))
    for i, la in enumerate(lam):
        _, _, vt = np.linalg.svd(mat(la))
        coeffs[i] = vt[-1]
    omega = lam**2 / params.length**2 * np.sqrt(params.bending_stiffness / params.rho_a)
    raw = ModeSet(params, lam, omega, coeffs, family)
    # normalise with the generalised mass, fix the sign so the tip moves positively
    m = np.diag(raw.mass_matrix)
    sign = np.where(raw.tip >= 0.0, 1.0, -1.0)
    coeffs = coeffs * (sign / np.sqrt(m))[:, None]
    for arr in (lam, omega, coeffs):
        arr.setflags(write=False)
    return ModeSet(params, lam, omega, coeffs, family)


def clamped_mass_modes(params: ArmParameters, n_modes: int = 2) -> ModeSet:
    """The first ``n_modes`` clamped-mass modes of the link (paper, NOTES section 2).

    Results are cached per (params, n_modes): sweeps rebuild the same nominal arm for every
    point.  The arrays of a ModeSet are read-only for that reason.

    Examples
    --------
    >>> from flexarm import TABLE_I, clamped_mass_modes
    >>> m = clamped_mass_modes(TABLE_I, 2)
    >>> round(float(m.beta_L[0]), 5)
    1.2796
    """
    return _clamped_mass_modes(params, _check_n(n_modes))


@lru_cache(maxsize=256)
def _clamped_mass_modes(params: ArmParameters, n: int) -> ModeSet:
    a = params.mass_ratio
    b = params.tip_inertia / (params.rho_a * params.length**3)
    lam = _find_roots(lambda la: frequency_function(la, a, b), n,
                      batch=lambda g: np.linalg.det(_bc_matrices(g, a, b)))
    return _build(params, lam, lambda la: _bc_matrix(la, a, b), "clamped")


def _pinned_bc(lam: float, a: float, b: float, c: float) -> np.ndarray:
    """Hub-inertia ('pinned') beam: w(0)=0, EI w''(0) = -J_hub omega^2 w'(0), tip as above.

    c = J_hub / (rho A L^3).  These are the constrained modes of a beam on a hub of
    inertia J_hub that is free to rotate; they are offered for comparison only.
    """
    m = _bc_matrix(lam, a, b)
    z = np.array([0.0])
    d1 = _basis(lam, z, 1)[:, 0] / lam
    d2 = _basis(lam, z, 2)[:, 0] / lam**2
    m[1] = (d2 + c * lam**3 * d1) / (1.0 + c * lam**3)
    return m


def pinned_modes(params: ArmParameters, n_modes: int = 2,
                 hub_inertia: float | None = None) -> ModeSet:
    """Modes of the beam pinned to a free hub of inertia J_hub (default J_J + N^2 J_M).

    The equations of motion of flexarm use :func:`clamped_mass_modes`; this family is
    provided to compare mode shapes (it includes the hub's rotation in the shape).
    Its rigid-body mode (lambda = 0) is left out.
    """
    n = _check_n(n_modes)
    a = params.mass_ratio
    b = params.tip_inertia / (params.rho_a * params.length**3)
    jh = (params.joint_inertia + params.gear_ratio**2 * params.motor_inertia
          if hub_inertia is None else hub_inertia)
    c = jh / (params.rho_a * params.length**3)
    lam = _find_roots(lambda la: float(np.linalg.det(_pinned_bc(la, a, b, c))), n,
                      lam_min=0.05)
    return _build(params, lam, lambda la: _pinned_bc(la, a, b, c), "pinned")
