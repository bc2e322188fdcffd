"""The plants a simulation integrates: the full flexible arm and the rigid slow model.

A plant wraps an :class:`flexarm.arm.ArmModel` and packs it into the flat arrays of the
compiled right-hand side (:mod:`flexarm.arm.kernel`).
"""

from __future__ import annotations

import numpy as np

from ..arm import ArmModel
from ..arm import kernel as pk
from .disturbance import Disturbance

__all__ = ["FlexiblePlant", "RigidPlant"]


class _Plant:
    rigid = False

    def __init__(self, model: ArmModel):
        self.model = model

    @property
    def name(self) -> str:
        return "rigid" if self.rigid else "flexible"

    @property
    def state_size(self) -> int:
        return self.model.layout.size

    def arrays(self):
        """The plant arrays of the compiled kernels (:meth:`ArmModel.kernel_arrays`).

        Build one tuple per simulation: the kernel writes into its scratch space."""
        return self.model.kernel_arrays(self.rigid)

    def rhs(self, t, x, tau_m, disturbance=None):
        """dx/dt through the compiled kernel (for tests and solve_ivp references)."""
        d = Disturbance() if disturbance is None else disturbance
        out = np.empty(self.state_size)
        pk.rhs(float(t), np.asarray(x, float), float(tau_m), *self.arrays(), d.kernel(),
               d.entry_code, out)
        return out

    @property
    def max_frequency(self) -> float:
        if self.rigid:
            return 0.0
        # margin for the stiffening of the top mode at speed is negligible (< 0.1 %)
        return self.model.max_frequency


class FlexiblePlant(_Plant):
    """The full nonlinear n-mode plant of :class:`ArmModel`."""


class RigidPlant(_Plant):
    """The slow model (eq. 22): rigid arm with the motor inertia reflected, q = 0."""

    rigid = True
