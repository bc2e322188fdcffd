"""What every section of ``flexarm reproduce`` shares: the paper's settings and the
number format of the tables."""

from __future__ import annotations

import numpy as np

__all__ = ["PAPER", "ANIMATION_FPS", "fmt", "best"]

#: frames per second of the report's animations (full run, --quick): at 15 fps the two
#: GIFs are 135 frames, about 2 s of a 7 s warm run (benchmarks/results.md)
ANIMATION_FPS = (15.0, 5.0)

PAPER = {"lambda": 70.0, "rho": 2.0, "disturbance_amplitude": 20.0, "disturbance_frequency": 1.0,
         "reference_amplitude": 2.0, "reference_frequency": 1.0, "sample_time": 1e-3,
         "Q": [100.0, 10.0, 10.0, 10.0], "R": 100.0, "n_modes": 2}


def fmt(v, spec=".4g"):
    return "diverged" if v is None else format(v, spec)



def best(candidates):
    """The (label, result, score) of the lowest finite score; None if there is none."""
    ok = [c for c in candidates if c[2] is not None and np.isfinite(c[2]) and c[1].success]
    return min(ok, key=lambda c: c[2]) if ok else None
