"""flexarm: modelling, control and simulation of flexible-joint / flexible-link arms.

The main pieces, each a separate object with a narrow interface:

* :class:`ArmParameters` (Table I by default) and :func:`clamped_mass_modes`;
* :class:`ArmModel`, the full nonlinear n-mode plant (mass matrix, energy, outputs,
  linearisation, chain frequencies);
* :class:`SingularPerturbation`, the slow / fast split of the paper;
* controllers (:class:`SMC`, :class:`FuzzySMC`, :class:`FastFeedback`,
  :class:`Composite`, :class:`PD`, :class:`ComputedTorque`, :class:`OpenLoop`), and
  :func:`design_flexible`, the documented design rules for the full flexible plant;
* :func:`simulate` with :class:`FlexiblePlant` / :class:`RigidPlant`, :class:`RK4`,
  :class:`Recorder`, :class:`Sensor`, :class:`Disturbance`.
"""

from .controllers import (
                          PAPER_FAST_GAIN,
                          PD,
                          SMC,
                          Composite,
                          ComputedTorque,
                          FastFeedback,
                          FuzzySMC,
                          OpenLoop,
                          fast_lqr,
                          fuzzy_delta_rho,
)
from .design import FlexibleDesign, design_flexible
from .errors import ConfigError, DesignError, FlexarmError, SimulationDiverged
from .model import NONLINEARITIES, ArmModel, StateLayout
from .modes import ModeSet, clamped_mass_modes, frequency_function, pinned_modes
from .parameters import TABLE_I, ArmParameters
from .perturbation import SingularPerturbation, controllable
from .references import NoReference, Quintic, Sine, TableReference
from .simulation import (
                          RK4,
                          Disturbance,
                          FlexiblePlant,
                          Recorder,
                          RigidPlant,
                          Sensor,
                          SimulationResult,
                          simulate,
)

__version__ = "0.1.0"

__all__ = [
    "ArmParameters", "TABLE_I", "ModeSet", "clamped_mass_modes", "pinned_modes",
    "frequency_function", "ArmModel", "StateLayout", "NONLINEARITIES",
    "SingularPerturbation", "controllable", "SMC", "FuzzySMC", "PD", "ComputedTorque",
    "OpenLoop", "FastFeedback", "Composite", "fast_lqr", "fuzzy_delta_rho",
    "PAPER_FAST_GAIN", "Sine", "Quintic", "TableReference", "NoReference", "FlexiblePlant",
    "RigidPlant", "Disturbance", "RK4", "Recorder", "Sensor", "SimulationResult", "simulate",
    "ConfigError", "DesignError", "FlexarmError", "SimulationDiverged", "FlexibleDesign",
    "design_flexible",
]
