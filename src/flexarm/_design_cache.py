"""Designs that simulate, kept on disk between runs, keyed by their inputs and the code.

The closed-loop plan (:mod:`flexarm.sim.closed_loop_plan`) costs some 125 simulations;
its result is a few numbers, a deterministic function of its inputs, of flexarm's own
source and of the numerical libraries.  It is kept as JSON in
``<FLEXARM_CACHE_DIR or ~/.cache/flexarm-designs>/<code hash>/<kind>-<input hash>.json``,
where the code hash covers every source file of the package and the versions of numpy,
scipy and numba: any edit or upgrade starts a fresh folder, as ``_jit`` does for the
compiled kernels.  ``FLEXARM_CACHE_DIR=off`` turns it off.  The cache is an optimisation:
a file that cannot be read or written is recomputed, never an error.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import os
import tempfile
from pathlib import Path

OFF = "off"


@functools.lru_cache(maxsize=1)
def code_hash() -> str:
    """sha256 of every .py file of the package (sorted by path) and the library versions."""
    import numba
    import numpy
    import scipy

    here = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for path in sorted(here.rglob("*.py")):
        h.update(str(path.relative_to(here)).encode())
        h.update(path.read_bytes())
    h.update(f"numpy {numpy.__version__} scipy {scipy.__version__} "
             f"numba {numba.__version__}".encode())
    return h.hexdigest()[:16]


def folder() -> Path | None:
    """The cache folder of this code, or None when the cache is off."""
    base = os.environ.get("FLEXARM_CACHE_DIR", "")
    if base.strip().lower() == OFF:
        return None
    base = base or os.path.join(os.path.expanduser("~"), ".cache", "flexarm-designs")
    return Path(base) / code_hash()


def _path(kind: str, key: str) -> Path | None:
    where = folder()
    if where is None:
        return None
    return where / f"{kind}-{hashlib.sha256(key.encode()).hexdigest()[:24]}.json"


def load(kind: str, key: str) -> dict | None:
    """The stored value of ``kind`` for the inputs ``key`` (their exact repr), or None."""
    path = _path(kind, key)
    if path is None:
        return None
    try:
        entry = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    # the full key is stored: a hash collision, or a hand-edited file, is a miss
    if not isinstance(entry, dict) or entry.get("key") != key:
        return None
    return entry.get("value")


def store(kind: str, key: str, value: dict) -> None:
    """Keep ``value`` (JSON-able) for ``key``; written atomically, failures ignored."""
    path = _path(kind, key)
    if path is None:
        return
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".json")
        with os.fdopen(fd, "w") as fh:
            json.dump({"key": key, "value": value}, fh)
        os.replace(tmp, path)
    except OSError:
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
