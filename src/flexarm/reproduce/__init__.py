"""``flexarm reproduce``: the paper's section V, recomputed from stated settings.

Every number in ``report.md`` and ``metrics.json`` is what the code computes from the
settings written next to it; nothing is fitted to the paper's printed values.  One module
per section of the report:

* :mod:`.rigid`: 1, SMC and fuzzy SMC on the rigid model, and Fig. 6 (the modes);
* :mod:`.lqr`: 2, the fast subsystem's LQR;
* :mod:`.flexible`: 3, the paper's composite on the full plant, and 4, the re-tuned one;
* :mod:`.rest_to_rest`: 5, the rest-to-rest move;
* :mod:`.rig`: 6, the paper's task on the rig (its sensors, estimator and feedforward);
* :mod:`.drive`: 7, the same on a real harmonic drive (friction, hysteresis, stiffness,
  lost motion), with and without the friction compensation;
* :mod:`.payload`: 8, the payload identified online on other payloads and through a
  capture;
* :mod:`.animation`: the animations of the best runs.
"""

from __future__ import annotations

import time
from pathlib import Path

from ..io.files import write_json, write_text
from ..io.tomlfile import dumps_toml
from .animation import animation_section
from .common import ANIMATION_FPS, PAPER, fmt
from .drive import drive_section
from .flexible import flexible_section, retuned_section
from .lqr import lqr_section
from .payload import payload_section
from .rest_to_rest import rest_to_rest_section
from .rig import rig_section
from .rigid import modes_section, rigid_section

__all__ = ["reproduce", "PAPER", "ANIMATION_FPS"]


def reproduce(out: Path, quick: bool = False) -> dict:
    """Run everything and write report.md, metrics.json, settings.toml and figures to out."""
    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    dur = 2.0 if quick else 5.0
    lines = ["# flexarm: reproduction of Jia et al., section V", "",
             "Computed by `flexarm reproduce` from the settings written beside each result "
             "(`settings.toml`); nothing is fitted to the paper's numbers. Table I with the "
             "density corrected to 2700 kg/m^3.", ""]
    metrics: dict = {}
    settings: dict = {"paper": dict(PAPER), "duration_s": dur}
    model = rigid_section(out, dur, lines, metrics, settings)
    modes_section(out, model, lines)
    lqr_section(lines, metrics, settings)
    flexible_section(out, dur, lines, metrics, settings)
    runs: dict = {}
    d = retuned_section(out, dur, lines, metrics, settings, runs)
    rest_to_rest_section(out, lines, metrics, settings, d, runs)
    rig_section(out, dur, lines, metrics, settings, runs, d)
    drive_section(out, dur, lines, metrics, settings, quick)
    payload_section(out, lines, metrics, settings, quick)
    animation_section(out, lines, metrics, runs, ANIMATION_FPS[1 if quick else 0])
    metrics["elapsed_s"] = time.perf_counter() - t0
    write_json(out / "metrics.json", metrics)
    write_text(out / "settings.toml", dumps_toml(settings) + "\n")
    write_text(out / "report.md", "\n".join(lines) + "\n")
    print(f"report written to {out / 'report.md'} ({metrics['elapsed_s']:.1f} s)")
    r = metrics["rigid"]
    print(f"  rigid SMC  max|e| = {fmt(r['smc']['max_abs_error_deg'])} deg, "
          f"fuzzy SMC max|e| = {fmt(r['fsmc']['max_abs_error_deg'])} deg")
    return metrics
