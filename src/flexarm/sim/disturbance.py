"""The disturbance E(t) and where it enters the plant."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..arm import kernel as pk
from ..errors import ConfigError

__all__ = ["Disturbance", "DISTURBANCE_ENTRIES"]

DISTURBANCE_ENTRIES = {"acceleration": pk.ENTRY_ACCELERATION,
                       "joint_torque": pk.ENTRY_JOINT, "motor_torque": pk.ENTRY_MOTOR}


@dataclass(frozen=True)
class Disturbance:
    """E(t) = amplitude sin(frequency t + phase) + offset at an explicit entry point.

    ``entry``: ``"acceleration"`` (the lumped uncertainty of eqs. 28-29: it adds E to the
    joint acceleration of the slow model; on the flexible plant it enters as the motor
    torque M_s E / N that gives the rigid arm that acceleration), ``"joint_torque"`` (N m
    on the hub) or ``"motor_torque"`` (N m on the rotor).  ``frequency`` is in rad/s.
    """

    amplitude: float = 0.0
    frequency: float = 1.0
    phase: float = 0.0
    offset: float = 0.0
    entry: str = "acceleration"

    def __post_init__(self):
        if self.entry not in DISTURBANCE_ENTRIES:
            raise ConfigError(f"disturbance.entry = {self.entry!r} is not allowed; choose one "
                              "of " + ", ".join(DISTURBANCE_ENTRIES))
        for key in ("amplitude", "frequency", "phase", "offset"):
            v = getattr(self, key)
            if not math.isfinite(v):
                raise ConfigError(f"disturbance.{key} = {v} is not finite")

    @property
    def entry_code(self) -> int:
        return DISTURBANCE_ENTRIES[self.entry]

    @property
    def active(self) -> bool:
        return self.amplitude != 0.0 or self.offset != 0.0

    def kernel(self) -> np.ndarray:
        kind = 1.0 if self.active else 0.0
        return np.array([kind, self.amplitude, self.frequency, self.phase, self.offset])

    def __call__(self, t):
        return self.amplitude * np.sin(self.frequency * np.asarray(t) + self.phase) + self.offset

    @property
    def bound(self) -> float:
        return abs(self.amplitude) + abs(self.offset)
