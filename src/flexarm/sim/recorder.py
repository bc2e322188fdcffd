"""What a simulation records, and how often."""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import ConfigError

__all__ = ["Recorder"]


@dataclass(frozen=True)
class Recorder:
    """Record the state at ``rate`` Hz (a multiple or divisor of the sample rate)."""

    rate: float = 1000.0

    def __post_init__(self):
        if not (math.isfinite(self.rate) and self.rate > 0):
            raise ConfigError(f"simulation.record_rate = {self.rate} is out of range: "
                              "must be > 0 (Hz)")

    def layout(self, sample_time: float, n_sub: int):
        """(n_sub adjusted, record every this many substeps)."""
        per_sample = self.rate * sample_time
        if per_sample <= 1.0 + 1e-9:
            every = round(1.0 / per_sample)
            if abs(every * per_sample - 1.0) > 1e-6:
                raise ConfigError(f"simulation.record_rate = {self.rate:g} Hz must divide the "
                                  f"sample rate {1 / sample_time:g} Hz or be a multiple of it")
            return n_sub, every * n_sub
        k = round(per_sample)
        if abs(k - per_sample) > 1e-6:
            raise ConfigError(f"simulation.record_rate = {self.rate:g} Hz must be a multiple of "
                              f"the sample rate {1 / sample_time:g} Hz or divide it")
        n_sub = k * math.ceil(n_sub / k)
        return n_sub, n_sub // k
