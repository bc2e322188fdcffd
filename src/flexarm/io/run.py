"""The output folder of one simulated run."""

from __future__ import annotations

from pathlib import Path

from .files import jsonable, write_csv, write_json, write_text
from .plotting import plot_run
from .tomlfile import dumps_toml

__all__ = ["write_run"]


def write_run(out_dir, result, metrics: dict, settings: dict, title: str = "") -> dict:
    """timeseries.csv, metrics.json, settings.toml and plot.png of one run into out_dir."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_csv(out_dir / "timeseries.csv", result.columns())
    write_json(out_dir / "metrics.json", metrics)
    write_text(out_dir / "settings.toml", "# resolved settings of this run (all defaults filled)\n"
               + dumps_toml(jsonable(settings)) + "\n")
    plot_run(result, out_dir / "plot.png", title)
    return {"timeseries": "timeseries.csv", "metrics": "metrics.json",
            "settings": "settings.toml", "plot": "plot.png"}
