r"""Linear analysis of the sampled-data closed loop (design aid and diagnostics).

The plant is linearised at rest (complex step) and discretised exactly with the zero-order
hold at the controller's sample time, :math:`x_{k+1} = \Phi x_k + \Gamma\tau_k`.  The
controller is linearised about rest (reference held at zero) by finite differences of its
own compiled law, including its memory :math:`m` (the fuzzy law's previous s and its
filtered :math:`\dot s`, the adapted gain):

.. math::

    \tau_k = -(F_x x_k + F_m m_k), \qquad m_{k+1} = G_x x_k + G_m m_k ,

so the loop is the linear system of :math:`(x, m)`.  A boundary-layer SMC, PD, computed
torque, the fast feedback and their composite are linear there; the fuzzy SMC is piecewise
linear inside its universes (the min t-norm), and is read along each state's positive
direction; a pure relay (``sgn`` with no boundary layer) contributes nothing.
"""

from __future__ import annotations

import numpy as np

from ..arm import ArmModel
from . import kernel as ck

__all__ = ["controller_gain", "controller_linearization", "sampled_closed_loop",
           "pole_summary", "zoh_plant"]


def _law(controller):
    """tau(y, cs) of a built-in law with the reference at zero, or None for other objects."""
    kernel = getattr(controller, "kernel", None)
    if kernel is None:
        return None
    cp, _, kf, aq, ctab, grid = kernel()
    if cp[ck.CP_PHI] == 0.0:
        # a pure relay rho sgn(s) has no small-signal gain: leave it out (its chattering
        # amplitude rho M_s / N is not a linear effect)
        cp = cp.copy()
        cp[ck.CP_RHO] = cp[ck.CP_RHOMIN] = cp[ck.CP_RHOMAX] = 0.0

    def tau(y, cs):
        return ck.control_step(0.0, y, 0.0, 0.0, 0.0, cp, cs, kf, aq, ctab, grid, ck.RULES,
                               ck.OUT_CENTRES, ck.OUT_HALF_WIDTH)
    return tau


def _rest_memory(controller):
    """The controller's memory after many samples at rest (steady, previous sample known)."""
    controller.reset()
    cs = controller.kernel()[1].copy()
    cs[ck.CS_HASPREV] = 1.0
    return cs


def controller_linearization(controller, model: ArmModel, step: float = 1e-9):
    """(F_x, F_m, G_x, G_m) of the controller linearised at rest, see the module docstring.

    The memory entries are ``flexarm.control.kernel.CS_MEMORY``; for controllers that are not
    built-in laws the memory is empty and F_x comes from ``step(0, x)``.
    """
    ns = model.layout.size
    x0 = model.rest_state()
    law = _law(controller)
    if law is None:
        return (controller_gain(controller, model, step), np.zeros(0), np.zeros((0, ns)),
                np.zeros((0, 0)))
    mem = ck.CS_MEMORY
    nm = mem.size
    cs0 = _rest_memory(controller)
    cs = cs0.copy()
    base = law(x0, cs)
    mem_next0 = cs[mem].copy()
    Fx, Gx = np.empty(ns), np.empty((nm, ns))
    for j in range(ns):
        x = x0.copy()
        x[j] += step
        cs = cs0.copy()
        Fx[j] = -(law(x, cs) - base) / step
        Gx[:, j] = (cs[mem] - mem_next0) / step
    Fm, Gm = np.empty(nm), np.empty((nm, nm))
    for i, idx in enumerate(mem):
        cs = cs0.copy()
        cs[idx] += step
        Fm[i] = -(law(x0, cs) - base) / step
        Gm[:, i] = (cs[mem] - mem_next0) / step
    controller.reset()
    return Fx, Fm, Gx, Gm


def controller_gain(controller, model: ArmModel, step: float = 1e-9) -> np.ndarray:
    """Row F with tau = -F x for small deviations from rest (reference held at zero).

    The static part only: for a law with memory see :func:`controller_linearization`.
    """
    law = _law(controller)
    if law is not None:
        return controller_linearization(controller, model, step)[0]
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


def zoh_plant(plant_model: ArmModel, sample_time: float, x0=None):
    """(Phi, Gamma): exact zero-order-hold discretisation of the plant linearised at x0
    (the matrices of ``plant_model.statespace(x0, sample_time=...)``)."""
    sysd = plant_model.statespace(x0, outputs=("theta_J",), sample_time=sample_time)
    return np.asarray(sysd.A), np.asarray(sysd.B)


def sampled_closed_loop(plant_model: ArmModel, controller, x0=None):
    """(A_cl, z-eigenvalues) of the linearised sampled-data loop on the state (x, m).

    The loop is stable when every eigenvalue lies inside the unit circle.  The rigid-body
    mode of the plant is included: a controller without position feedback leaves z = 1.
    The controller's memory m (see :func:`controller_linearization`) adds its own
    eigenvalues; entries the torque never depends on (directly or through other memory)
    are dropped, since their eigenvalues (z = 1 for an unused record) say nothing about
    the loop.
    """
    Phi, Gam = zoh_plant(plant_model, controller.sample_time, x0)
    Fx, Fm, Gx, Gm = controller_linearization(controller, controller.model)
    # keep only memory that the torque depends on, directly or through other memory
    used = np.abs(Fm) > 0
    for _ in range(Fm.size):
        used = used | (np.abs(Gm[used]).sum(axis=0) > 0)
    Fm, Gx, Gm = Fm[used], Gx[used], Gm[np.ix_(used, used)]
    ns, nm = Phi.shape[0], Fm.size
    Acl = np.zeros((ns + nm, ns + nm))
    Acl[:ns, :ns] = Phi - Gam @ Fx[None, :]
    Acl[:ns, ns:] = -Gam @ Fm[None, :]
    Acl[ns:, :ns] = Gx
    Acl[ns:, ns:] = Gm
    return Acl, np.linalg.eigvals(Acl)


def pole_summary(z, Ts):
    """Continuous-equivalent poles s = log(z)/Ts: (frequency rad/s, damping ratio), sorted."""
    z = np.asarray(z, complex)
    z = z[np.abs(z) > 1e-12]  # pure delays (z = 0) have no continuous equivalent
    s = np.log(z) / Ts
    wn = np.abs(s)
    zeta = np.where(wn > 0, -s.real / np.where(wn > 0, wn, 1), 1.0)
    order = np.argsort(wn)
    return [(float(wn[i]), float(zeta[i]), complex(z[i])) for i in order if s[i].imag >= 0]
