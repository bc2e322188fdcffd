"""How the arm is controlled: references, the control laws, the singular-perturbation
split they are designed on, design rules and linear analysis.

Layer 2 of flexarm (``docs/architecture.md``): it imports :mod:`flexarm.arm` and nothing
above it.
"""

from .analysis import controller_linearization, pole_summary, sampled_closed_loop, zoh_plant
from .composite import Composite
from .design import FlexibleDesign, design_flexible
from .fast import PAPER_FAST_GAIN, FastFeedback, fast_lqr
from .laws import PD, SMC, ComputedTorque, Controller, FuzzySMC, OpenLoop, fuzzy_delta_rho
from .perturbation import SingularPerturbation, controllable
from .references import MoveSequence, NoReference, Quintic, Reference, Sine, TableReference

__all__ = ["Controller", "OpenLoop", "SMC", "FuzzySMC", "PD", "ComputedTorque", "FastFeedback",
           "Composite", "fast_lqr", "fuzzy_delta_rho", "PAPER_FAST_GAIN", "SingularPerturbation",
           "controllable", "FlexibleDesign", "design_flexible", "Reference", "NoReference",
           "Sine", "Quintic", "MoveSequence", "TableReference", "controller_linearization",
           "pole_summary", "sampled_closed_loop", "zoh_plant"]
