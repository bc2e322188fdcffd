"""The result of a simulation, in the style of ``scipy.integrate.solve_ivp``."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..arm import ArmModel
from .disturbance import Disturbance
from .kernel import STATUS_OK

__all__ = ["SimulationResult"]


@dataclass
class SimulationResult:
    """Outcome of :func:`simulate` (in the style of ``scipy.integrate.solve_ivp``).

    Attributes
    ----------
    t : ndarray (m,)
        Record times, s.
    y : ndarray (m, 2n+4)
        States at the record times (layout of :class:`flexarm.arm.StateLayout`).
    tau : ndarray (m,)
        Motor torque held at each record time, N m.
    ref : ndarray (m, 3)
        Reference angle, rate, acceleration.
    status : int
        0 success, -1 diverged.
    message : str
    z : ndarray (samples, channels)
        What the controller measured at each sample (``z_labels`` names the channels:
        the state names for the ideal measurement, the sensors' outputs for the rig's);
        with a record rate below the sample rate, at each recorded sample only (every
        ``info["z_every"]``-th: the record rate bounds a long run's memory).
    """

    t: np.ndarray
    y: np.ndarray
    tau: np.ndarray
    ref: np.ndarray
    status: int
    message: str
    model: ArmModel
    plant: str
    sample_time: float
    substeps: int
    disturbance: Disturbance
    has_reference: bool = True
    info: dict = field(default_factory=dict)
    z: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    z_labels: list = field(default_factory=list)

    @property
    def success(self) -> bool:
        return self.status == STATUS_OK

    @property
    def theta_J(self):
        return self.y[:, 1]

    @property
    def theta_M(self):
        return self.y[:, 0]

    @property
    def error(self):
        """Tracking error e = theta_J - theta*, rad."""
        return self.y[:, 1] - self.ref[:, 0]

    @property
    def u_tip(self):
        return self.model.tip_deflection(self.y)

    @property
    def root_strain(self):
        return self.model.root_strain(self.y)

    def columns(self) -> dict[str, np.ndarray]:
        """The time series as named columns (the layout of ``timeseries.csv``)."""
        lay = self.model.layout
        cols = {"t": self.t, "theta_M": self.y[:, 0], "theta_J": self.y[:, 1],
                "dtheta_M": self.y[:, lay.dtheta_M], "dtheta_J": self.y[:, lay.dtheta_J]}
        for i in range(lay.n_modes):
            cols[f"q_{i + 1}"] = self.y[:, 2 + i]
        cols["u_tip"] = self.u_tip
        cols["root_strain"] = self.root_strain
        cols["tau_M"] = self.tau
        for i in range(lay.n_modes):
            cols[f"dq_{i + 1}"] = self.y[:, lay.n_dof + 2 + i]
        if self.has_reference:
            cols["theta_ref"] = self.ref[:, 0]
            cols["error"] = self.error
        if "payload" in self.info:   # an online payload estimate (flexarm.control.payload)
            cols["payload_estimate_kg"] = self.info["payload"]["estimate_kg"]
            cols["payload_std_kg"] = self.info["payload"]["std_kg"]
        return cols
