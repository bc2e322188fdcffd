"""What can be read off the arm's state: tip deflection and position, strain, deflected shape.

Functions of an :class:`flexarm.arm.model.ArmModel` and a state (or an array of states,
last axis = state); :class:`ArmModel` exposes each as a method of the same name.
"""

from __future__ import annotations

import numpy as np

__all__ = ["tip_deflection", "root_strain", "tip_position", "deflection"]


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
    """Beam deflection u(x_s) at stations xs (m) for state x."""
    return np.asarray(x)[2:2 + model.n_modes] @ model.modes.shape(xs)
