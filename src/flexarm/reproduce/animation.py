"""The report's animations: the best run of the sinusoid and of the move."""

from __future__ import annotations

from .common import best as _best
from .common import fmt as _fmt

__all__ = ["animation_section"]


def animation_section(out, lines, metrics, runs, fps):
    """GIFs of the best controller of the sinusoid (section 4) and of the move (section 5)."""
    from ..io.animation import animate

    lines += ["## Animations", "",
              f"The arm as simulated (deflection to scale, {fps:g} frames per second, real "
              "time), drawn by `flexarm animate` from the model's own deflected shape: hub, "
              "beam, payload, the rigid reference line at theta* (dashed), the tip's recent "
              "path, and the hub error and torque so far. Each shows the best-scoring run of "
              "its task over sections 4 to 6.", ""]
    metrics["animations"] = {}
    for key, name, score in (("sine", "paper sinusoid, full plant", "max abs e [deg]"),
                             ("rest_to_rest", "rest-to-rest move", "residual tip [mm]")):
        best = _best(runs.get(key, []))
        if best is None:
            lines += [f"No stable run of the {name} to animate.", ""]
            continue
        label, res, value = best
        path = out / f"animation_{key}.gif"
        info = animate(res.model, res.columns(), path, fps,
                       title=f"{name}: {label}")
        metrics["animations"][key] = {"file": path.name, "run": label, "frames": info.frames,
                                      "fps": fps, "render_s": info.render_s}
        others = ", ".join(f"{lab} {_fmt(v)}" for lab, _, v in runs[key] if lab != label)
        lines += [f"{name.capitalize()}: {label} ({score} {_fmt(value)}; "
                  f"{others}), {info.frames} frames.", "",
                  f"![{name}]({path.name})", ""]
