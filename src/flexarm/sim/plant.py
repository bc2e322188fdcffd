"""The plants a simulation integrates: the full flexible arm and the rigid slow model.

A plant wraps an :class:`flexarm.arm.ArmModel` and packs it into the flat arrays of the
compiled right-hand side (:mod:`flexarm.arm.kernel`).
"""

from __future__ import annotations

import numpy as np

from ..arm import ArmModel
from ..arm import kernel as pk
from ..arm.drive import Drive
from ..errors import ConfigError
from .disturbance import Disturbance

__all__ = ["FlexiblePlant", "RigidPlant"]


class _Plant:
    rigid = False

    def __init__(self, model: ArmModel, drive: Drive | None = None):
        self.model = model
        self.drive = Drive() if drive is None else drive
        if self.rigid and not self.drive.ideal:
            raise ConfigError("simulation.plant = 'rigid' has no gear to twist: [drive] is "
                              "for the flexible plant")

    def energy(self, x) -> float:
        """T + V of the undamped plant at x, J: the kinetic energy, the drive's spring
        (:meth:`flexarm.arm.drive.Drive.potential`) and the beam's bending; without the
        energy a friction or hysteresis bristle holds (it is not in x)."""
        m = self.model
        p = m.params
        x = np.asarray(x, float)
        e, _ = self.drive.error(x[0])
        delta = x[0] / p.gear_ratio + float(e) - x[1]
        q = x[m.layout.q]
        return float(m.kinetic_energy(x) + self.drive.potential(delta, p.gear_stiffness)
                     + m.bending_energy(q))

    @property
    def name(self) -> str:
        return "rigid" if self.rigid else "flexible"

    @property
    def state_size(self) -> int:
        return self.model.layout.size

    def arrays(self):
        """The plant arrays of the compiled kernels (:meth:`ArmModel.kernel_arrays`).

        Build one tuple per simulation: the kernel writes into its scratch space."""
        arrays = self.model.kernel_arrays(self.rigid)
        if not self.drive.ideal:
            arrays[0][pk.SP_DRIVE:pk.SP_SIZE] = self.drive.kernel(self.model.params)
        return arrays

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
        if self.drive.has_memory:    # a stuck bristle is a spring on its shaft
            return max(self.model.max_frequency, self.drive.bristle_frequency(self.model.params))
        return self.model.max_frequency

    @property
    def explicit_rate(self) -> float:
        """The largest decay rate, 1/s, that ETD4 integrates explicitly besides the link's:
        the drive's bristle micro-damping (:meth:`flexarm.arm.drive.Drive.explicit_rate`)."""
        return 0.0 if self.rigid else self.drive.explicit_rate(self.model.params)


    @property
    def hysteresis_frequency(self) -> float:
        """The drive's hysteresis element on its stiff branch, rad/s
        (:meth:`flexarm.arm.drive.Drive.hysteresis_frequency`); 0 without one."""
        return 0.0 if self.rigid else self.drive.hysteresis_frequency(self.model.params)


class FlexiblePlant(_Plant):
    """The full nonlinear n-mode plant of :class:`ArmModel`."""


class RigidPlant(_Plant):
    """The slow model (eq. 22): rigid arm with the motor inertia reflected, q = 0."""

    rigid = True
