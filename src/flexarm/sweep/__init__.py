"""Robustness sweeps: plan, execution (local processes or Dask), store, summary.

Layer 6 of flexarm (``docs/architecture.md``): a sweep point is a scenario
(:mod:`flexarm.scenario`); this package imports that and the layers below it.
"""

from .plan import (
           PLAN_NAME,
           Sample,
           SweepDefinition,
           SweepPlan,
           Vary,
           parse_sample,
           parse_vary,
           plan_sweep,
)
from .run import SweepOutcome, make_backend, run_point, run_sweep

__all__ = ["Vary", "Sample", "SweepDefinition", "SweepPlan", "SweepOutcome", "parse_vary",
           "parse_sample", "plan_sweep", "run_point", "run_sweep", "make_backend", "PLAN_NAME"]
