"""The yardstick: the same sampled-data loop written the way a user would in plain numpy.

A Python right-hand side built from ArmModel's matrices (np.linalg.solve of the mass
matrix), RK4 substeps between samples, and the controller's law in Python.
"""

import numpy as np


def reference_openloop(model, tau_of_t, duration, Ts, n_sub):
    p = model.params
    nd = model.n_modes + 2
    K = model.stiffness_matrix()
    D = model.damping_matrix()

    def f(x, tau):
        M = model.mass_matrix(x)
        c = model.velocity_forces(x)
        Q = np.zeros(nd)
        Q[0] = tau
        rhs = Q - c - K @ x[:nd] - D @ x[nd:]
        return np.concatenate([x[nd:], np.linalg.solve(M, rhs)])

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
    del p
    return np.array(out)
