r"""A payload caught or released at the tip during a run: the model after it and the
contact law (issue 23).

**The model after the change keeps the run's coordinates.**  The assumed modes are the
clamped-mass modes of the payload the run started with.  After a change of tip mass
:math:`m_p \to m_p + \Delta m` (and of tip inertia :math:`J_p \to J_p + \Delta J`) the
same shapes stay a valid Ritz basis (:meth:`flexarm.arm.modes.ModeSet.with_payload`):
their bending stiffness :math:`\int EI\phi_i''\phi_j''` is still
:math:`\mathrm{diag}(\omega_i^2)`, since it does not involve the payload, and only the
modal mass changes, from the identity to
:math:`I + \Delta m\,\phi(L)\phi(L)^T + \Delta J\,\phi'(L)\phi'(L)^T`.  So the state, the
records and every output (tip deflection, strain, positions) mean the same before and
after, and no projection between bases is needed.  On Table I at n = 2 the basis of
0.2 kg gives the first two chain frequencies of a 0.15-0.4 kg payload within 2e-6 and
7.5e-5 of its own modes' (``tests/test_capture.py``).  Only ``"elastica"`` takes another payload's
basis: the other links' equations assume the identity modal mass.

**The contact law.**
- *A capture* (both changes >= 0): an object at rest in the plane, caught by the tip, a
  perfectly plastic impact.  The impulsive forces act between the tip and the object;
  the gear and the motor carry finite torques only, and the axis's reaction does no
  work on the coordinates.  So the generalised momentum of arm and object is conserved,
  the object's being zero before:

  .. math::

      M_{after}(x)\,\dot x^+ = M_{before}(x)\,\dot x^- ,

  positions unchanged.  Its rows are the momentum balance of each coordinate.  The motor's
  rate is unchanged, and the link's angular momentum about the axis (the momentum of
  theta_J) passes to link and object.  The kinetic energy lost,
  :math:`\tfrac12\dot x^{-T}(M_b - M_b M_a^{-1} M_b)\dot x^-`, is >= 0.
- *A release* (both changes <= 0): the object leaves with the tip's velocity and carries
  its own momentum away.  The arm's velocities are continuous, and the energy that goes
  is the object's kinetic energy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError, nonnegative
from .model import ArmModel

__all__ = ["PayloadChange", "payload_change", "after_change", "impact"]


@dataclass(frozen=True)
class PayloadChange:
    """At ``time`` (s), the tip's payload becomes ``tip_mass`` (kg) and, if given,
    ``tip_inertia`` (kg m^2 about the tip): a capture when it grows, a release when it
    shrinks (module docstring)."""

    time: float
    tip_mass: float
    tip_inertia: float | None = None

    def __post_init__(self):
        for key in ("time", "tip_mass", "tip_inertia"):
            v = getattr(self, key)
            if v is not None or key != "tip_inertia":
                object.__setattr__(self, key, nonnegative(f"events.{key}", v))

    def describe(self) -> dict:
        d = {"time": self.time, "tip_mass": self.tip_mass}
        if self.tip_inertia is not None:
            d["tip_inertia"] = self.tip_inertia
        return d


def after_change(model: ArmModel, tip_mass: float,
                 tip_inertia: float | None = None) -> ArmModel:
    """The model with the tip's payload changed, in ``model``'s coordinates (module
    docstring)."""
    if model.nonlinearity != "elastica":
        raise ConfigError(f"events: a payload changed during a run needs model.nonlinearity "
                          f"= 'elastica' (given {model.nonlinearity!r}): the other links' "
                          "equations assume the modes of their own payload")
    J = model.params.tip_inertia if tip_inertia is None else float(tip_inertia)
    p0 = model.params
    params = p0.replace(tip_mass=float(tip_mass), tip_inertia=J)
    dm, dJ = params.tip_mass - p0.tip_mass, params.tip_inertia - p0.tip_inertia
    if (dm > 0 and dJ < 0) or (dm < 0 and dJ > 0):
        raise ConfigError(f"events: tip_mass {p0.tip_mass:g} -> {params.tip_mass:g} kg and "
                          f"tip_inertia {p0.tip_inertia:g} -> {params.tip_inertia:g} kg m^2 "
                          "change in opposite directions: a capture grows both, a release "
                          "shrinks both")
    modes = model.modes.with_payload(params.tip_mass, params.tip_inertia)
    return ArmModel(params, model.n_modes, model.nonlinearity, modes=modes)


def impact(before: ArmModel, after: ArmModel, x):
    """(state after, info) of the contact law (module docstring) at the state ``x``, the
    payload changing from ``before``'s to ``after``'s (:func:`after_change`).  ``info``:
    ``kind`` ("capture", "release" or "none"), the payloads, the kinetic energy before
    and after (J) and the link's angular momentum about the axis before and after (N m s;
    a capture's includes the caught object)."""
    x = np.asarray(x, float)
    p0, p1 = before.params, after.params
    nd = before.n_modes + 2
    v0 = x[nd:]
    M0, M1 = before.mass_matrix(x), after.mass_matrix(x)
    if p1.tip_mass > p0.tip_mass or p1.tip_inertia > p0.tip_inertia:
        kind = "capture"
        v1 = np.linalg.solve(M1, M0 @ v0)
    else:
        same = (p1.tip_mass, p1.tip_inertia) == (p0.tip_mass, p0.tip_inertia)
        kind = "none" if same else "release"
        v1 = v0.copy()
    out = x.copy()
    out[nd:] = v1
    info = {"kind": kind, "tip_mass_kg": [p0.tip_mass, p1.tip_mass],
            "tip_inertia_kg_m2": [p0.tip_inertia, p1.tip_inertia],
            "kinetic_energy_J": [float(0.5 * v0 @ M0 @ v0), float(0.5 * v1 @ M1 @ v1)],
            # the momentum of theta_J: the link's (and object's) angular momentum
            "angular_momentum_Nms": [float((M0 @ v0)[1]), float((M1 @ v1)[1])]}
    return out, info


def payload_change(model: ArmModel, x, tip_mass: float, tip_inertia: float | None = None):
    """(model after, state after, info) of a payload change at the state ``x``: the
    model of :func:`after_change` and the contact law of :func:`impact`."""
    after = after_change(model, tip_mass, tip_inertia)
    return (after, *impact(model, after, x))
