"""The sampled-data loop: plants, disturbance, sensor, integrator, recorder, the compiled
closed loop, its result and the metrics of a run.

Layer 3 of flexarm (``docs/architecture.md``): it imports :mod:`flexarm.arm` and
:mod:`flexarm.control` and nothing above them.
"""

from ..arm.sensors import Sensor
from .disturbance import DISTURBANCE_ENTRIES, Disturbance
from .integrator import ETD4, INTEGRATORS, RK4, default_integrator
from .loop import divergence_bounds, simulate
from .metrics import rest_to_rest_metrics, run_metrics, tracking_metrics
from .plant import FlexiblePlant, RigidPlant
from .recorder import Recorder
from .result import SimulationResult

__all__ = ["FlexiblePlant", "RigidPlant", "Disturbance", "DISTURBANCE_ENTRIES", "RK4", "ETD4",
           "INTEGRATORS", "default_integrator",
           "Recorder", "Sensor", "SimulationResult", "simulate", "divergence_bounds",
           "run_metrics", "tracking_metrics", "rest_to_rest_metrics"]
