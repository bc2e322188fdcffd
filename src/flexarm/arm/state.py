"""The layout of the plant's state vector."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["StateLayout"]


@dataclass(frozen=True)
class StateLayout:
    """Index map of the state vector x = [theta_M, theta_J, q_1..q_n, and their rates]."""

    n_modes: int

    @property
    def n_dof(self) -> int:
        return self.n_modes + 2

    @property
    def size(self) -> int:
        return 2 * self.n_dof

    theta_M = 0
    theta_J = 1

    @property
    def q(self) -> slice:
        return slice(2, 2 + self.n_modes)

    @property
    def dtheta_M(self) -> int:
        return self.n_dof

    @property
    def dtheta_J(self) -> int:
        return self.n_dof + 1

    @property
    def dq(self) -> slice:
        return slice(self.n_dof + 2, 2 * self.n_dof)

    def names(self) -> list[str]:
        n = self.n_modes
        return (["theta_M", "theta_J"] + [f"q_{i + 1}" for i in range(n)]
                + ["dtheta_M", "dtheta_J"] + [f"dq_{i + 1}" for i in range(n)])

