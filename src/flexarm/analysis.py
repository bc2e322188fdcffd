"""Linear analysis of the sampled-data closed loop (design aid and diagnostics).

The plant is linearised at rest (complex step), discretised exactly with the zero-order
hold at the controller's sample time, and closed with the controller's own compiled law,
whose gain is read off by finite differences in its linear region (a boundary-layer SMC,
PD, computed torque, fast feedback and their composite are linear there).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from .model import ArmModel

__all__ = ["controller_gain", "sampled_closed_loop", "pole_summary"]


def controller_gain(controller, model: ArmModel, step: float = 1e-9) -> np.ndarray:
    """Row F with tau = -F x for small deviations from rest (reference held at zero)."""
    ns = model.layout.size
    x0 = model.rest_state()
    controller.reset()
    base = controller.step(0.0, x0)
    F = np.empty(ns)
    for j in range(ns):
        controller.reset()
        x = x0.copy()
        x[j] += step
        F[j] = -(controller.step(0.0, x) - base) / step
    controller.reset()
    return F


def sampled_closed_loop(plant_model: ArmModel, controller, x0=None):
    """(Phi - Gamma F, z-eigenvalues) of the linearised sampled-data loop.

    The loop is stable when every eigenvalue lies inside the unit circle.  The rigid-body
    mode of the plant is included: a controller without position feedback leaves z = 1.
    """
    A, B = plant_model.linearize(x0)
    Ts = controller.sample_time
    ns = A.shape[0]
    big = np.zeros((ns + 1, ns + 1))
    big[:ns, :ns] = A * Ts
    big[:ns, ns:] = B * Ts
    E = scipy.linalg.expm(big)
    Phi, Gam = E[:ns, :ns], E[:ns, ns:]
    F = controller_gain(controller, controller.model)
    Acl = Phi - Gam @ F[None, :]
    return Acl, np.linalg.eigvals(Acl)


def pole_summary(z, Ts):
    """Continuous-equivalent poles s = log(z)/Ts: (frequency rad/s, damping ratio), sorted."""
    z = np.asarray(z, complex)
    s = np.log(z) / Ts
    wn = np.abs(s)
    zeta = np.where(wn > 0, -s.real / np.where(wn > 0, wn, 1), 1.0)
    order = np.argsort(wn)
    return [(float(wn[i]), float(zeta[i]), complex(z[i])) for i in order if s[i].imag >= 0]
