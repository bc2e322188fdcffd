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

A measurement-feedback controller (:class:`flexarm.control.lti.LinearController`, e.g.
the rig's LQG) is closed around any plant model through the plant's own sensor
linearisation (:func:`measured_closed_loop`): the loop of an n = 2 design on an n = 8
plant, with the unmodelled modes aliased, and what each channel's gain does there
(:func:`controller_response`, :func:`spillover`, :func:`noise_budget`).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from ..arm import ArmModel
from . import kernel as ck

__all__ = ["clamped_frequencies", "controller_gain", "controller_linearization",
           "sampled_closed_loop",
           "pole_summary", "zoh_plant", "measured_closed_loop", "block_closed_loop",
           "sampled_plant", "block_response", "block_torque_response", "controller_response",
           "spillover", "noise_budget", "disturbance_response"]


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


# --- a measurement-feedback controller (LinearController) on any plant ----------------
def _block(controller):
    """(A, B, Bw, C, D) of a LinearController without a nonlinear law."""
    if getattr(controller, "law", None) is not None:
        raise ValueError("the loop of a controller with a nonlinear law is not linear here")
    return controller.A, controller.B, controller.Bw, controller.C[:1], controller.D[:1]


def measured_closed_loop(controller, plant_model: ArmModel, sensors=None):
    """(A_cl, eigenvalues, n_plant) of a :class:`~flexarm.control.lti.LinearController`
    (no law) closed around ``plant_model`` linearised at rest, unsaturated.

    The plant is sampled exactly (ZOH) and measured through its own modes
    (``sensors.linearize(plant_model)``: the gauge and the accelerometer see every mode
    the plant has), so unmodelled modes appear, aliased where they lie above the Nyquist
    frequency.  The loop state is (plant, controller[, the torque held one sample late,
    with a computation delay]).
    """
    sensors = controller.measurement if sensors is None else sensors
    return block_closed_loop(_block(controller), controller.sample_time, sensors,
                             plant_model)


def sampled_plant(plant_model: ArmModel, sample_time: float, sensors):
    """(Phi, Gamma, C): the plant's ZOH at rest and its measurement by ``sensors``."""
    Pp, Pg = zoh_plant(plant_model, sample_time)
    Cp = np.eye(Pp.shape[0]) if sensors.ideal else sensors.linearize(plant_model)[0]
    return Pp, Pg, Cp


def block_closed_loop(blocks, sample_time, sensors, plant_model: ArmModel | None,
                      plant=None):
    """:func:`measured_closed_loop` of a block (A, B, Bw, C, D) (row 0 of C, D: the
    torque) before it is made a controller; ``plant``: a :func:`sampled_plant` to reuse."""
    A, B, Bw, C, D = blocks
    C, D = C[:1], D[:1]
    Pp, Pg, Cp = sampled_plant(plant_model, sample_time, sensors) if plant is None else plant
    n, nc = Pp.shape[0], A.shape[0]
    delay = int(sensors.delay)
    N = n + nc + delay
    Acl = np.zeros((N, N))
    # v = C c + D Cp x: the torque deviation computed at this sample
    v = np.zeros((1, N))
    v[0, :n] = D @ Cp
    v[0, n:n + nc] = C
    if delay:
        Acl[:n, :n] = Pp
        Acl[:n, -1] = Pg[:, 0]
        Acl[-1] = v[0]
    else:
        Acl[:n] = Pg @ v
        Acl[:n, :n] += Pp
    Acl[n:n + nc, :n] = B @ Cp
    Acl[n:n + nc, n:n + nc] = A
    Acl[n:n + nc] += np.outer(Bw, v[0])
    return Acl, np.linalg.eigvals(Acl), n


def block_response(blocks, sample_time, sensors, plant, zs, b_plant, b_block,
                   channel: int, b_held: float = 0.0) -> np.ndarray:
    """c (z I - Acl)^-1 b at each z of ``zs`` on :func:`block_closed_loop`'s loop
    (``plant``: its :func:`sampled_plant`): measurement channel ``channel``'s reading for
    an input entering the plant's state as ``b_plant``, the block's as ``b_block`` and,
    with a computation delay, the torque held for the next sample as ``b_held``."""
    Acl, _, n = block_closed_loop(blocks, sample_time, sensors, None, plant)
    nc = blocks[0].shape[0]
    b = np.zeros(Acl.shape[0], dtype=complex)
    b[:n] = b_plant
    b[n:n + nc] = b_block
    if Acl.shape[0] > n + nc:
        b[n + nc:] = b_held
    c = plant[2][channel]
    eye = np.eye(Acl.shape[0])
    return np.array([c @ np.linalg.solve(z * eye - Acl, b)[:n] for z in zs])


def block_torque_response(blocks, sample_time, sensors, plant_model: ArmModel | None,
                          omegas, channel: int, plant=None) -> np.ndarray:
    """A torque added at the motor, which the block does not know of, to measurement
    channel ``channel``'s reading (per N m, complex, per omega in rad/s) on the block's
    loop: what a feedforward torque mis-planned by that much leaves in the reading."""
    if plant is None:
        plant = sampled_plant(plant_model, sample_time, sensors)
    zs = np.exp(1j * np.asarray(omegas, float) * sample_time)
    return block_response(blocks, sample_time, sensors, plant, zs, plant[1][:, 0], 0.0,
                          channel)


def controller_response(controller, omegas) -> np.ndarray:
    """|d tau / d z_j| of the unsaturated controller at the frequencies ``omegas``
    (rad/s), per channel: (len(omegas), channels), N m per channel unit.  The block's own
    torque input (B_w w, w = v) is closed inside."""
    A, B, Bw, C, D = _block(controller)
    Ts = controller.sample_time
    Ai = A + np.outer(Bw, C[0])
    Bi = B + np.outer(Bw, D[0])
    delay = int(controller.measurement.delay)
    out = np.empty((len(omegas), B.shape[1]))
    eye = np.eye(A.shape[0])
    for i, w in enumerate(omegas):
        zz = np.exp(1j * w * Ts)
        G = C @ np.linalg.solve(zz * eye - Ai, Bi) + D
        out[i] = np.abs(G[0] / zz if delay else G[0])
    return out


def spillover(controller, plant_model: ArmModel):
    """Each plant mode's decay rate open loop and in the closed loop (the loop pole
    nearest its open-loop z-pole), for the modes the controller's model does not have
    (and all others): a list of dicts, frequency ascending."""
    Pp, _ = zoh_plant(plant_model, controller.sample_time)
    Ts = controller.sample_time
    z_open = np.linalg.eigvals(Pp)
    _, z_cl, _ = measured_closed_loop(controller, plant_model)
    out = []
    for z in z_open:
        if z.imag <= 1e-12:
            continue
        s = np.log(z) / Ts
        j = int(np.argmin(np.abs(z_cl - z)))
        sc = np.log(z_cl[j]) / Ts
        out.append({"omega": float(abs(s)), "aliased_omega": float(abs(s.imag)),
                    "open_decay_per_s": float(-s.real), "closed_decay_per_s": float(-sc.real),
                    "closed_abs_z": float(abs(z_cl[j]))})
    return sorted(out, key=lambda d: d["omega"])


def noise_budget(controller, plant_model: ArmModel) -> dict:
    """Stationary rms of the hub error (rad), the tip deflection (m) and the torque
    (N m) caused by each channel's measurement error (white, of the sensors' covariance:
    quantisation as white q^2/12) on the linearised loop: {label: {...}, "all": {...}}."""
    import scipy.linalg as sl

    sensors = controller.measurement
    Acl, _, n = measured_closed_loop(controller, plant_model)
    A, B, Bw, C, D = _block(controller)
    _, Pg = zoh_plant(plant_model, controller.sample_time)
    N = Acl.shape[0]
    nc = A.shape[0]
    p = B.shape[1]
    Rv = sensors.covariance()
    delay = int(sensors.delay)
    # the noise enters like the measurement: v gets D v, the block B v (and Bw D v)
    Bv = np.zeros((N, p))
    Bv[n:n + nc] = B + np.outer(Bw, D[0])
    Cu = np.zeros((1, N))
    if delay:
        Bv[-1] = D[0]
        Cu[0, -1] = 1.0
        Du = np.zeros((1, p))
    else:
        Bv[:n] = Pg @ D
        Cp, _ = sensors.linearize(plant_model)
        Cu[0, :n] = D @ Cp
        Cu[0, n:n + nc] = C
        Du = D
    Ce = np.zeros((1, N))
    Ce[0, 1] = 1.0
    Ct = np.zeros((1, N))
    Ct[0, 2:2 + plant_model.n_modes] = plant_model.modes.tip
    out = {}
    for c in list(range(p)) + ["all"]:
        R = Rv if c == "all" else np.diag(np.where(np.arange(p) == c, np.diag(Rv), 0.0))
        X = sl.solve_discrete_lyapunov(Acl, Bv @ R @ Bv.T)
        key = "all" if c == "all" else sensors.labels()[c]
        out[key] = {"hub_rms_rad": float(np.sqrt(max((Ce @ X @ Ce.T)[0, 0], 0.0))),
                    "tip_rms_m": float(np.sqrt(max((Ct @ X @ Ct.T)[0, 0], 0.0))),
                    "torque_rms_Nm": float(np.sqrt(max((Cu @ X @ Cu.T + Du @ R @ Du.T)[0, 0],
                                                       0.0)))}
    return out


def disturbance_response(controller, plant_model: ArmModel, amplitude: float,
                         omega: float = 1.0):
    """(hub, tip) amplitudes (rad, m) of the linearised loop's response to a motor-torque
    disturbance amplitude sin(omega t) (the acceleration entry E is M_s E/N of it)."""
    Acl, _, n = measured_closed_loop(controller, plant_model)
    _, Pg = zoh_plant(plant_model, controller.sample_time)
    Bd = np.zeros((Acl.shape[0], 1))
    Bd[:n] = Pg
    zz = np.exp(1j * omega * controller.sample_time)
    G = np.linalg.solve(zz * np.eye(Acl.shape[0]) - Acl, Bd)
    return (float(abs(G[1, 0]) * amplitude),
            float(abs(G[2:2 + plant_model.n_modes, 0] @ plant_model.modes.tip) * amplitude))


def clamped_frequencies(model) -> np.ndarray:
    """The beam's natural frequencies with the hub held (rad/s, ascending): the zeros of
    the torque-to-joint-encoder channel, and the modes a stiff hub servo leaves the beam."""
    M = model.mass_matrix(model.rest_state())
    K = model.stiffness_matrix()
    w2 = scipy.linalg.eigh(K[2:, 2:], M[2:, 2:], eigvals_only=True)
    return np.sqrt(np.abs(np.sort(w2)))
