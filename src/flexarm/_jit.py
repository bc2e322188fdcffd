"""Where numba keeps the compiled kernels, keyed by the kernels' own source.

numba's ``cache=True`` invalidates a cached function only when the file that defines it
changes.  The closed loop inlines the plant and controller kernels from other modules, so
an edit (or an upgrade) of those alone would silently reuse stale machine code.  Keying the
cache folder by a hash of all kernel sources makes any change recompile everything.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

KERNEL_SOURCES = ("arm/kernel.py", "control/kernel.py", "sim/kernel.py", "_jit.py")


def kernel_source_hash() -> str:
    here = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for name in KERNEL_SOURCES:
        h.update(name.encode())
        h.update((here / name).read_bytes())
    return h.hexdigest()[:16]


def configure_cache() -> str:
    """Point numba's cache at <NUMBA_CACHE_DIR or ~/.cache/flexarm-numba>/<source hash>."""
    import numba

    base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(
        os.path.expanduser("~"), ".cache", "flexarm-numba")
    folder = os.path.join(base, kernel_source_hash())
    numba.config.CACHE_DIR = folder
    return folder


CACHE_DIR = configure_cache()
