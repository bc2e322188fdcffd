"""What can be read off the arm's state: tip deflection and position, strain, deflected shape.

Functions of an :class:`flexarm.arm.model.ArmModel` and a state (or an array of states,
last axis = state); :class:`ArmModel` exposes each as a method of the same name.
"""

from __future__ import annotations

import numpy as np

from .quadrature import slope_integral

__all__ = ["tip_deflection", "root_strain", "tip_position", "deflection", "beam_position"]


def _q(model, x):
    return np.asarray(x)[..., 2:2 + model.n_modes]


def tip_deflection(model, x) -> np.ndarray:
    """u(L, t) in m, the tip's transverse deflection in the hub frame."""
    return _q(model, x) @ model.modes.tip


def root_strain(model, x) -> np.ndarray:
    """Bending strain at the beam surface at the root, (h/2) u''(0): what gauges read."""
    return 0.5 * model.params.thickness * (_q(model, x) @ model.modes.root_curvature)


def tip_position(model, x) -> np.ndarray:
    """Tip coordinates (X, Y) in the plane, m, shape (..., 2).

    Both stiffened models draw the tip in by the foreshortening q^T D(L) q / 2.
    """
    x = np.asarray(x)
    q = _q(model, x)
    th = x[..., 1]
    u = q @ model.modes.tip
    ax = np.full_like(u, model.params.length)
    if model.nonlinearity in ("stiffened", "stiffened_second_order"):
        ax = ax - 0.5 * np.einsum("...i,ij,...j->...", q, model.modes.slope_gram, q)
    return np.stack([ax * np.cos(th) - u * np.sin(th), ax * np.sin(th) + u * np.cos(th)],
                    axis=-1)


def deflection(model, x, xs) -> np.ndarray:
    """Beam deflection u(x_s) at stations xs (m) for state x, shape (...,) + xs.shape."""
    return _q(model, x) @ model.modes.shape(xs)


def beam_position(model, x, xs) -> np.ndarray:
    """Plane coordinates (X, Y) of the beam at stations xs (m), shape (..., len(xs), 2).

    A beam point at x_s lies at (x_s + s(x_s), u(x_s)) in the hub frame, turned by
    theta_J.  For both stiffened models s(x_s) = -q^T D(x_s) q / 2 is the foreshortening
    (``D`` of :func:`flexarm.arm.quadrature.slope_integral`), so the station x_s = L is
    :func:`tip_position` (to rounding); the other models keep s = 0, as their tip does.
    """
    x = np.asarray(x, dtype=float)
    xs = np.atleast_1d(np.asarray(xs, dtype=float))
    q = _q(model, x)
    u = deflection(model, x, xs)
    ax = np.broadcast_to(xs, u.shape)
    if model.nonlinearity in ("stiffened", "stiffened_second_order"):
        D = slope_integral(model.modes, xs)
        ax = ax - 0.5 * np.einsum("...i,pij,...j->...p", q, D, q)
    th = x[..., 1, None]
    c, s = np.cos(th), np.sin(th)
    return np.stack([ax * c - u * s, ax * s + u * c], axis=-1)
