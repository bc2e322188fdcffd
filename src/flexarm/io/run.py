"""The output folder of one simulated run."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from .files import jsonable, write_csv, write_json, write_text
from .plotting import plot_run
from .tomlfile import dumps_toml, load_toml

__all__ = ["write_run", "read_run"]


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


def read_run(run_dir) -> tuple[dict, dict]:
    """The time series (columns by name) and the settings of a folder :func:`write_run` wrote.

    The settings are returned as read, unchecked: resolving them into a model is for the
    layers above.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise ConfigError(f"run folder {str(run_dir)!r} not found")
    ts, st = run_dir / "timeseries.csv", run_dir / "settings.toml"
    for f in (ts, st):
        if not f.is_file():
            raise ConfigError(f"run folder {str(run_dir)!r} has no {f.name}; write one with "
                              f"flexarm simulate SCENARIO.toml --out {run_dir}")
    with ts.open() as fh:
        names = fh.readline().strip().split(",")
    try:
        with warnings.catch_warnings():  # an empty file is reported below, in one line
            warnings.simplefilter("ignore")
            data = np.loadtxt(ts, delimiter=",", skiprows=1, ndmin=2)
    except ValueError as exc:
        raise ConfigError(f"{str(ts)!r} is not a numeric CSV: {exc}") from None
    if data.shape[0] < 1 or data.shape[1] != len(names):
        raise ConfigError(f"{str(ts)!r} has {data.shape[1]} columns of data under "
                          f"{len(names)} names, or no rows")
    return {k: data[:, i] for i, k in enumerate(names)}, load_toml(st)
