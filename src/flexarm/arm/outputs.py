r"""What can be read off the arm's state: angles, tip deflection and position, surface
strain, tip acceleration, deflected shape.

Functions of an :class:`flexarm.arm.model.ArmModel` and a state (or an array of states,
last axis = state); :class:`ArmModel` exposes each as a method of the same name.  They
work on complex input, so :func:`flexarm.arm.linear.statespace` differentiates them by
complex step.

The beam's place in the hub frame is each link model's own kinematics
(:class:`flexarm.arm.link.Link`: ``tip_transverse``, ``tip_axial``, ``tip_slope``,
``beam_points``, ``tip_normal_acceleration``), so a new link model brings its outputs with
it.  For the displacement-field models the tip is at :math:`p = (a, b)`,
:math:`b = u(L) = \phi(L)^Tq`, :math:`a = L` for ``"paper"`` and ``"linear"`` and
:math:`a = L - \tfrac12 q^TD(L)q` (the foreshortening of the inextensible beam) for both
stiffened models; for ``"elastica"``, :math:`p = \int_0^L(\cos\alpha, \sin\alpha)`,
exactly.  The surface strain :math:`(h/2)\kappa` is linear in q for every model: the
curvature is :math:`\phi''^Tq`, exactly for ``"elastica"`` (:math:`\kappa = \alpha'`)
and to the small-slope order of the others' bending energy.
"""

from __future__ import annotations

import numpy as np

__all__ = ["OUTPUTS", "tip_deflection", "tip_axial", "tip_slope", "root_strain",
           "surface_strain", "tip_position", "tip_acceleration", "deflection",
           "beam_position", "output_function"]

#: the outputs a rig has sensors for (plus the tip deflection), in the order of
#: :func:`output_function`'s default
OUTPUTS = ("theta_M", "theta_J", "u_tip", "root_strain", "tip_acceleration")


def _q(model, x):
    return np.asarray(x)[..., 2:2 + model.n_modes]


def tip_deflection(model, x) -> np.ndarray:
    """u(L, t) in m, the tip's transverse deflection in the hub frame (``"elastica"``:
    int_0^L sin alpha ds)."""
    return model.link.tip_transverse(_q(model, x))


def tip_axial(model, x) -> np.ndarray:
    """The tip's axial coordinate in the hub frame, m (L when the model does not draw the
    beam in)."""
    return model.link.tip_axial(_q(model, x))


def tip_slope(model, x) -> np.ndarray:
    """Angle of the beam's tangent at the tip relative to the hub, rad."""
    return model.link.tip_slope(_q(model, x))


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
    """Tip coordinates (X, Y) in the plane, m, shape (..., 2): the hub-frame
    (:func:`tip_axial`, :func:`tip_deflection`) turned by theta_J."""
    x = np.asarray(x)
    q = _q(model, x)
    th = x[..., 1]
    u = model.link.tip_transverse(q)
    ax = model.link.tip_axial(q)
    return np.stack([ax * np.cos(th) - u * np.sin(th), ax * np.sin(th) + u * np.cos(th)],
                    axis=-1)


def tip_acceleration(model, x, tau_M=0.0, tau_J=0.0, acc=None):
    r"""Inertial acceleration of the tip normal to the beam there, m/s^2: what a tip
    accelerometer reads (planar motion, no gravity).

    The rigid tangential, Coriolis, centripetal and elastic parts, from the link's own
    kinematics (``Link.tip_normal_acceleration``); at rest it is
    :math:`L\ddot\theta_J + \ddot u(L)`.  The accelerations come from the model itself
    at the held torques ``tau_M`` (motor, N m) and ``tau_J`` (on the joint, N m), or are
    given as ``acc`` (ddtheta_M, ddtheta_J, ddq: a planned trajectory's).  One state at a
    time (the dynamics are evaluated once per call).
    """
    x = np.asarray(x)
    nd = model.n_modes + 2
    if acc is None:
        acc = model.accelerations(x, tau_M, tau_J)
    acc = np.asarray(acc)
    return model.link.tip_normal_acceleration(x[2:nd], x[nd + 1], x[nd + 2:], acc[1],
                                              acc[2:])


def deflection(model, x, xs) -> np.ndarray:
    """The beam's transverse coordinate in the hub frame at stations xs (m) for state x,
    shape (...,) + (len(xs),): u(x_s) = phi(x_s).q, or for ``"elastica"`` the integral of
    sin(alpha) to the arc length x_s."""
    return model.link.beam_points(_q(model, x), xs)[1]


def beam_position(model, x, xs) -> np.ndarray:
    """Plane coordinates (X, Y) of the beam at stations xs (m), shape (..., len(xs), 2).

    The hub-frame point of the link's kinematics (``Link.beam_points``) turned by
    theta_J: (x_s - q^T D(x_s) q / 2, u(x_s)) for both stiffened models (``D`` of
    :func:`flexarm.arm.quadrature.slope_integral`), (x_s, u(x_s)) for ``"paper"`` and
    ``"linear"``, the integrals of (cos alpha, sin alpha) for ``"elastica"``.  The station
    x_s = L is :func:`tip_position` (to rounding).
    """
    x = np.asarray(x, dtype=float)
    ax, u = model.link.beam_points(_q(model, x), xs)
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
