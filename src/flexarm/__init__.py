"""flexarm: modelling, control and simulation of flexible-joint / flexible-link arms.

The package is layered (``docs/architecture.md``): :mod:`flexarm.arm` (what the arm is),
:mod:`flexarm.control` (how it is controlled), :mod:`flexarm.sim` (the sampled-data loop),
:mod:`flexarm.io` (files and figures), :mod:`flexarm.scenario`, :mod:`flexarm.sweep`, and
the applications :mod:`flexarm.reproduce` and :mod:`flexarm.cli`.  The main pieces, each a
separate object with a narrow interface, are re-exported here:

* :class:`ArmParameters` (Table I by default) and :func:`clamped_mass_modes`;
* :class:`ArmModel`, the full nonlinear n-mode plant (mass matrix, energy, outputs,
  linearisation, chain frequencies);
* :class:`SingularPerturbation`, the slow / fast split of the paper;
* controllers (:class:`SMC`, :class:`FuzzySMC`, :class:`FastFeedback`,
  :class:`Composite`, :class:`PD`, :class:`ComputedTorque`, :class:`OpenLoop`), and
  :func:`design_flexible`, the documented design rules for the full flexible plant;
* :func:`simulate` with :class:`FlexiblePlant` / :class:`RigidPlant`, :class:`ETD4` /
  :class:`RK4`,
  :class:`Recorder`, :class:`Sensor`, :class:`Disturbance`;
* the rig controller, from the rig's own sensors (:class:`SensorSet`): a task
  (:class:`RigTask`: a sine, a move, a sequence of moves, a given path), its rules
  (:class:`RigRules`), and :func:`rig_controller`, the design flexarm runs
  (``docs/rig.md``).
"""

from ._version import __version__
from .arm import (
    NONLINEARITIES,
    TABLE_I,
    ArmModel,
    ArmParameters,
    ModeSet,
    SensorSet,
    StateLayout,
    clamped_mass_modes,
    frequency_function,
    pinned_modes,
)
from .arm.capture import PayloadChange
from .arm.drive import Drive
from .control import (
    PAPER_FAST_GAIN,
    PD,
    SMC,
    Composite,
    ComputedTorque,
    FastFeedback,
    FlexibleDesign,
    FuzzySMC,
    MoveSequence,
    NoReference,
    OpenLoop,
    Quintic,
    Sine,
    SingularPerturbation,
    TableReference,
    controllable,
    design_flexible,
    fast_lqr,
    fuzzy_delta_rho,
)
from .control.rig import RigRules, RigTask
from .errors import ConfigError, DesignError, FlexarmError, SimulationDiverged
from .sim import (
    ETD4,
    RK4,
    Disturbance,
    FlexiblePlant,
    Recorder,
    RigidPlant,
    Sensor,
    SimulationResult,
    simulate,
)
from .sim.closed_loop_plan import rig_controller

__all__ = [
    "PayloadChange", "Drive",
    "ArmParameters", "TABLE_I", "ModeSet", "clamped_mass_modes", "pinned_modes",
    "frequency_function", "ArmModel", "StateLayout", "NONLINEARITIES",
    "SingularPerturbation", "controllable", "SMC", "FuzzySMC", "PD", "ComputedTorque",
    "OpenLoop", "FastFeedback", "Composite", "fast_lqr", "fuzzy_delta_rho",
    "PAPER_FAST_GAIN", "Sine", "Quintic", "MoveSequence", "TableReference", "NoReference",
    "FlexiblePlant", "SensorSet", "RigTask", "RigRules", "rig_controller",
    "RigidPlant", "Disturbance", "RK4", "ETD4", "Recorder", "Sensor", "SimulationResult",
    "simulate",
    "ConfigError", "DesignError", "FlexarmError", "SimulationDiverged", "FlexibleDesign",
    "design_flexible", "__version__",
]
