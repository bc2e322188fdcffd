"""The yardstick: the same sampled-data loop written the way a user would in plain numpy.

A Python right-hand side built from ArmModel's public matrices and forces (``mass_matrix``,
``velocity_forces``, ``potential_forces`` (the gear spring, Omega^2 q and, for the default
"stiffened" model, the quartic curvature term), ``damping_matrix``; ``np.linalg.solve`` of
the mass matrix), classical RK4 substeps between samples, and the controller's law in
Python.

For the closed loop the torque comes from the flexarm controller's Python-level
``step(t, y)`` (one call per sample, the same law, memory and saturation as the compiled
loop), so that the yardstick differs from flexarm only in how the plant is integrated
and how the loop is driven; this is documented in ``results.md``.
"""

import numpy as np


def _plant_rhs(model):
    """f(t, x, tau_m) of the full plant from ArmModel's public methods."""
    nd = model.n_modes + 2
    D = model.damping_matrix()

    def f(x, tau):
        M = model.mass_matrix(x)
        c = model.velocity_forces(x)
        Q = np.zeros(nd)
        Q[0] = tau
        rhs = Q - c - model.potential_forces(x) - D @ x[nd:]
        return np.concatenate([x[nd:], np.linalg.solve(M, rhs)])

    return f


def _rk4_sample(f, x, tau, d_torque, t, h, n_sub):
    """One sample of the held torque tau (plus the disturbance torque d_torque(t) at each
    stage time): n_sub classical RK4 steps of size h from (t, x)."""
    for _ in range(n_sub):
        k1 = f(x, tau + d_torque(t))
        k2 = f(x + 0.5 * h * k1, tau + d_torque(t + 0.5 * h))
        k3 = f(x + 0.5 * h * k2, tau + d_torque(t + 0.5 * h))
        k4 = f(x + h * k3, tau + d_torque(t + h))
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += h
    return x


def reference_openloop(model, tau_of_t, duration, Ts, n_sub):
    f = _plant_rhs(model)
    x = model.rest_state()
    h = Ts / n_sub
    out = [x.copy()]
    for k in range(round(duration / Ts)):
        tau = tau_of_t(k * Ts)
        for _ in range(n_sub):
            k1 = f(x, tau)
            k2 = f(x + 0.5 * h * k1, tau)
            k3 = f(x + 0.5 * h * k2, tau)
            k4 = f(x + h * k3, tau)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(x.copy())
    return np.array(out)


def reference_closed_loop(model, controller, duration, Ts, n_sub, x0, disturbance=None):
    """The sampled-data closed loop: ZOH torque from ``controller.step(t, y)``, RK4 between.

    ``disturbance``: a flexarm.Disturbance with entry ``"acceleration"`` (the lumped
    uncertainty), applied as the motor torque M_s E(t) / N, evaluated at each RK4 stage
    time.  Returns the states at the sample instants, shape (samples + 1, 2n + 4), and
    the held torques, shape (samples,).
    """
    f = _plant_rhs(model)
    if disturbance is not None and disturbance.entry != "acceleration":
        raise ValueError("the reference implements the acceleration entry only")
    a_d = 0.0 if disturbance is None else disturbance.amplitude
    w_d = 0.0 if disturbance is None else disturbance.frequency
    ph_d = 0.0 if disturbance is None else disturbance.phase
    off_d = 0.0 if disturbance is None else disturbance.offset
    gain_d = model.slow_inertia / model.params.gear_ratio

    def d_torque(t):
        return gain_d * (a_d * np.sin(w_d * t + ph_d) + off_d)

    x = np.array(x0, dtype=float)
    h = Ts / n_sub
    n_samples = round(duration / Ts)
    out = np.empty((n_samples + 1, x.size))
    out[0] = x
    taus = np.empty(n_samples)
    controller.reset()
    for k in range(n_samples):
        t = k * Ts
        tau = float(controller.step(t, x.copy()))
        taus[k] = tau
        x = _rk4_sample(f, x, tau, d_torque, t, h, n_sub)
        out[k + 1] = x
    return out, taus


def reference_rig_loop(model, controller, sensors, duration, Ts, n_sub, x0,
                       disturbance=None):
    """The rig's sampled-data loop in plain numpy: at each sample the sensors read the
    state (the accelerometer from the Python dx/dt under the held torque and E(t)), the
    seeded noise is added and the encoders quantised (``SensorSet.exact``,
    ``noise_array``, ``quantize``), the controller's ``step(t, z)`` gives the torque, and
    RK4 integrates the plant between samples with the torque held.  Returns the states at
    the samples, shape (samples + 1, 2n + 4), and the held torques."""
    f = _plant_rhs(model)
    nd = model.n_modes + 2
    gain_d = model.slow_inertia / model.params.gear_ratio
    a_d = 0.0 if disturbance is None else disturbance.amplitude
    w_d = 0.0 if disturbance is None else disturbance.frequency

    def d_torque(t):
        return gain_d * a_d * np.sin(w_d * t)

    x = np.array(x0, dtype=float)
    h = Ts / n_sub
    n_samples = round(duration / Ts)
    noise = sensors.noise_array(n_samples)
    out = np.empty((n_samples + 1, x.size))
    out[0] = x
    taus = np.empty(n_samples)
    held = 0.0
    controller.reset()
    for k in range(n_samples):
        t = k * Ts
        acc = f(x, held + d_torque(t))[nd:]
        z = sensors.exact(model, x, acc=acc)
        if noise.shape[0]:
            z = z + noise[k]
        tau = float(controller.step(t, sensors.quantize(z)))
        taus[k] = held = tau
        x = _rk4_sample(f, x, tau, d_torque, t, h, n_sub)
        out[k + 1] = x
    return out, taus
