r"""What can be read off the arm's state: angles, tip deflection and position, surface
strain, tip acceleration, deflected shape.

Functions of an :class:`flexarm.arm.model.ArmModel` and a state (or an array of states,
last axis = state); :class:`ArmModel` exposes each as a method of the same name.  They
work on complex input, so :func:`flexarm.arm.linear.statespace` differentiates them by
complex step.

The tip's place in the hub frame is :math:`p = (a, b)`, :math:`b = u(L) = \phi(L)^Tq`;
:math:`a = L` for ``"paper"`` and ``"linear"``, and :math:`a = L - \tfrac12 q^TD(L)q`
(the foreshortening of the inextensible beam) for both stiffened models.  The beam's
tangent at the tip points along :math:`(a', b') = (1 - \tfrac12 u'^2, u')` for the
stiffened models and :math:`(1, u')` for the others, :math:`u' = \phi'(L)^Tq`.
"""

from __future__ import annotations

import numpy as np

from .quadrature import slope_integral

__all__ = ["OUTPUTS", "tip_deflection", "root_strain", "surface_strain", "tip_position",
           "tip_acceleration", "deflection", "beam_position", "output_function"]

#: the outputs a rig has sensors for (plus the tip deflection), in the order of
#: :func:`output_function`'s default
OUTPUTS = ("theta_M", "theta_J", "u_tip", "root_strain", "tip_acceleration")


def _q(model, x):
    return np.asarray(x)[..., 2:2 + model.n_modes]


def _draws_in(model) -> bool:
    return model.nonlinearity in ("stiffened", "stiffened_second_order")


def tip_deflection(model, x) -> np.ndarray:
    """u(L, t) in m, the tip's transverse deflection in the hub frame."""
    return _q(model, x) @ model.modes.tip


def root_strain(model, x) -> np.ndarray:
    """Bending strain at the beam surface at the root, (h/2) u''(0): what gauges read
    (the face on the side of negative u, stretched when u'' > 0)."""
    return 0.5 * model.params.thickness * (_q(model, x) @ model.modes.root_curvature)


def surface_strain(model, x, position: float = 0.0) -> np.ndarray:
    """Bending strain (h/2) u''(x_s) at the beam surface, ``position`` x_s m from the root.

    The strain of the surface on the side of negative u, stretched when u'' > 0 (as
    :func:`root_strain`); a gauge on the other face reads its negative.
    """
    if position == 0.0:
        return root_strain(model, x)
    return 0.5 * model.params.thickness * (_q(model, x) @ model.modes.shape(position, 2))


def tip_position(model, x) -> np.ndarray:
    """Tip coordinates (X, Y) in the plane, m, shape (..., 2).

    Both stiffened models draw the tip in by the foreshortening q^T D(L) q / 2.
    """
    x = np.asarray(x)
    q = _q(model, x)
    th = x[..., 1]
    u = q @ model.modes.tip
    ax = np.full_like(u, model.params.length)
    if _draws_in(model):
        ax = ax - 0.5 * np.einsum("...i,ij,...j->...", q, model.modes.slope_gram, q)
    return np.stack([ax * np.cos(th) - u * np.sin(th), ax * np.sin(th) + u * np.cos(th)],
                    axis=-1)


def tip_acceleration(model, x, tau_M=0.0, tau_J=0.0, acc=None):
    r"""Inertial acceleration of the tip normal to the beam there, m/s^2: what a tip
    accelerometer reads (planar motion, no gravity).

    In the hub frame, turning at :math:`\dot\theta`, the tip's inertial acceleration is
    :math:`\ddot p + 2\dot\theta\,J\dot p + \ddot\theta\,Jp - \dot\theta^2 p`
    (:math:`J` the rotation by +90 deg): the elastic, Coriolis, rigid tangential and
    centripetal parts.  Its component along the unit normal :math:`(-b', a')/|(a', b')|`
    of the tip's tangent (module docstring) is returned; at rest it is
    :math:`L\ddot\theta_J + \ddot u(L)`.  The accelerations come from the model itself at
    the held torques ``tau_M`` (motor, N m) and ``tau_J`` (on the joint, N m), or are
    given as ``acc`` (ddtheta_M, ddtheta_J, ddq: a planned trajectory's).  One state at a
    time.
    """
    x = np.asarray(x)
    n = model.n_modes
    nd = n + 2
    if acc is None:
        acc = model.accelerations(x, tau_M, tau_J)
    q, dq, ddq = x[2:nd], x[nd + 2:], acc[2:]
    dth, ddth = x[nd + 1], acc[1]
    tip, slope = model.modes.tip, model.modes.tip_slope
    b, db, ddb = q @ tip, dq @ tip, ddq @ tip
    s = q @ slope                                   # u'(L)
    if _draws_in(model):
        D = model.modes.slope_gram
        a = model.params.length - 0.5 * (q @ D @ q)
        da = -(q @ D @ dq)
        dda = -(dq @ D @ dq + q @ D @ ddq)
        ta = 1.0 - 0.5 * s * s
    else:
        a = model.params.length
        da = dda = 0.0 * b
        ta = 1.0 + 0.0 * s
    ax = dda - 2.0 * dth * db - ddth * b - dth * dth * a
    ay = ddb + 2.0 * dth * da + ddth * a - dth * dth * b
    return (-s * ax + ta * ay) / np.sqrt(ta * ta + s * s)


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


def output_function(model, names=OUTPUTS, strain_position: float = 0.0):
    """``y(x, tau_M)``: the named outputs of one state, as an array.

    Names are those of :data:`OUTPUTS` or any state name of :class:`StateLayout`
    (``"q_1"``, ``"dtheta_M"``, ...).  ``root_strain`` is read ``strain_position`` m from
    the root (a gauge need not sit at the root).  Works on complex input.
    """
    from ..errors import ConfigError

    states = model.layout.names()
    known = tuple(OUTPUTS) + tuple(states)
    for name in names:
        if name not in known:
            raise ConfigError(f"output {name!r} is not known; choose from "
                              + ", ".join(known))

    def y(x, tau_M=0.0):
        x = np.asarray(x)
        out = []
        for name in names:
            if name == "u_tip":
                out.append(tip_deflection(model, x))
            elif name == "root_strain":
                out.append(surface_strain(model, x, strain_position))
            elif name == "tip_acceleration":
                out.append(tip_acceleration(model, x, tau_M))
            else:
                out.append(x[states.index(name)])
        return np.array(out, dtype=np.result_type(x, tau_M, float))
    return y
