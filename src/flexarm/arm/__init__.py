"""What the arm is: its parameters, assumed modes, equations of motion, and their
compiled right-hand side.

Layer 1 of flexarm (``docs/architecture.md``): it imports nothing of flexarm but
:mod:`flexarm.errors` and the numba cache set-up.
"""

from .link import (
    NONLINEARITIES,
    ElasticaLink,
    ForeshortenedLink,
    Link,
    QuadraticLink,
    make_link,
)
from .model import ArmModel
from .modes import MAX_MODES, ModeSet, clamped_mass_modes, frequency_function, pinned_modes
from .parameters import TABLE_I, ArmParameters
from .sensors import SENSOR_KINDS, Sensor, SensorSet, SensorSpec
from .state import StateLayout

__all__ = ["ArmParameters", "TABLE_I", "ModeSet", "MAX_MODES", "clamped_mass_modes",
           "pinned_modes", "frequency_function", "ArmModel", "StateLayout", "NONLINEARITIES",
           "Link", "QuadraticLink", "ForeshortenedLink", "ElasticaLink", "make_link", "Sensor",
           "SensorSet", "SensorSpec", "SENSOR_KINDS"]
