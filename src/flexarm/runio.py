"""Writing run outputs so that nothing is ever left half-written.

Each file is written to a temporary name in the same folder and renamed into place
(atomic on POSIX), so an interrupted run leaves either the old file or the new one.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path

import numpy as np

from .tomlio import dumps_toml

__all__ = ["atomic_path", "write_text", "write_json", "write_csv", "write_run"]


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_text(path, text: str) -> None:
    with atomic_path(path) as tmp:
        Path(tmp).write_text(text)


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return _jsonable(obj.item())
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def write_json(path, data) -> None:
    write_text(path, json.dumps(_jsonable(data), indent=2, allow_nan=False) + "\n")


def write_csv(path, columns: dict[str, np.ndarray]) -> None:
    names = list(columns)
    data = np.column_stack([np.asarray(columns[k], float) for k in names])
    with atomic_path(path) as tmp:
        np.savetxt(tmp, data, delimiter=",", header=",".join(names), comments="", fmt="%.10g")


def write_run(out_dir, result, metrics: dict, settings: dict, title: str = "") -> dict:
    """timeseries.csv, metrics.json, settings.toml and plot.png of one run into out_dir."""
    from .plotting import plot_run

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_csv(out_dir / "timeseries.csv", result.columns())
    write_json(out_dir / "metrics.json", metrics)
    write_text(out_dir / "settings.toml", "# resolved settings of this run (all defaults filled)\n"
               + dumps_toml(_jsonable(settings)) + "\n")
    plot_run(result, out_dir / "plot.png", title)
    return {"timeseries": "timeseries.csv", "metrics": "metrics.json",
            "settings": "settings.toml", "plot": "plot.png"}
