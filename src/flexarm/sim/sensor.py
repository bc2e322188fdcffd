"""What the controller measures: the state with encoder quantisation and seeded noise."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError

__all__ = ["Sensor"]


@dataclass(frozen=True)
class Sensor:
    """Measurement: full state, plus optional encoder quantisation and seeded noise.

    ``quantization``: encoder resolution (rad) of (theta_M, theta_J); 0 = ideal.
    ``noise_std``: standard deviation added to every state (scalar or per state).
    """

    quantization: tuple[float, float] = (0.0, 0.0)
    noise_std: float | tuple[float, ...] = 0.0
    seed: int = 0

    def quant_array(self) -> np.ndarray:
        q = np.asarray(self.quantization, float).ravel()
        if q.size == 1:
            q = np.repeat(q, 2)
        if q.size != 2 or np.any(q < 0) or not np.all(np.isfinite(q)):
            raise ConfigError("simulation.quantization must be one or two values >= 0 (rad)")
        return q

    def noise_array(self, n_samples: int, n_states: int) -> np.ndarray:
        std = np.asarray(self.noise_std, float).ravel()
        if np.any(std < 0) or not np.all(np.isfinite(std)):
            raise ConfigError("simulation.noise_std must be >= 0")
        if not np.any(std > 0):
            return np.zeros((0, n_states))
        if std.size not in (1, n_states):
            raise ConfigError(f"simulation.noise_std needs 1 or {n_states} values")
        rng = np.random.default_rng(self.seed)
        return rng.standard_normal((n_samples, n_states)) * std
