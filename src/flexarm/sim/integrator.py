"""The integrator between samples: fixed-step RK4, its step set by the plant's fastest mode.

The step is derived from the fastest mode of the plant: ``n_sub = ceil(Ts * omega_max /
omega_h)`` substeps per sample, with ``omega_h = 0.5`` by default (11 substeps per ms at
n = 2).  At that step RK4 damps the top (gear) mode by about ``(omega h)^6 / 144 = 1e-4``
per step.  Against DOP853 at rtol 1e-10 (``tests/test_integrator.py``) the default step is
accurate to about 1e-6 of peak on the joint angle and tip deflection in open loop (measured
4e-8 and 4e-7) and in the re-tuned closed loop, and to about 4e-4 with a stiff
continuous-time fast feedback at Ts = 0.2 ms; the model's own error against a
geometrically exact beam is about 1e-3 (``docs/fidelity.md``).  Halving omega_h cuts the
integration error by 16.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import ConfigError

__all__ = ["RK4"]


@dataclass(frozen=True)
class RK4:
    """Fixed-step classical RK4 between samples, step set by the fastest mode.

    ``omega_h``: the largest omega_max * h allowed.  ``min_substeps`` applies to
    plants without fast modes (the rigid model).
    """

    omega_h: float = 0.5
    min_substeps: int = 4

    def __post_init__(self):
        if not 0.0 < self.omega_h <= 2.0:
            raise ConfigError(f"simulation.omega_h = {self.omega_h} is out of range: "
                              "must be > 0 and <= 2 (RK4 is unstable beyond 2.8)")
        if not 1 <= self.min_substeps <= 100000:
            raise ConfigError(f"simulation.min_substeps = {self.min_substeps} is out of range: "
                              "allowed 1 to 100000")

    def substeps(self, plant, sample_time: float) -> int:
        """Substeps per sample: the step keeps omega_max h <= omega_h."""
        return max(self.min_substeps,
                   math.ceil(sample_time * plant.max_frequency / self.omega_h - 1e-9))
