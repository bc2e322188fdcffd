"""Shared by the energy-conservation tests: the undamped plant under a tight DOP853."""

import numpy as np
from scipy.integrate import solve_ivp


def dop853_energy_run(model, x0, duration=10.0, samples=201):
    """(relative max drift of T + V, solution) over ``duration`` at rtol 1e-10."""
    sol = solve_ivp(model.rhs, (0.0, duration), x0, method="DOP853", rtol=1e-10, atol=1e-12,
                    t_eval=np.linspace(0.0, duration, samples))
    assert sol.success, sol.message
    E = np.array([model.energy(y) for y in sol.y.T])
    return float(np.abs(E - E[0]).max() / E[0]), sol
