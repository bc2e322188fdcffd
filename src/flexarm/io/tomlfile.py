"""Reading scenario TOML (stdlib tomllib) and writing resolved settings back (tomli-w)."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import tomli_w

from ..errors import ConfigError

__all__ = ["load_toml", "dumps_toml"]


def load_toml(path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"scenario file {str(path)!r} not found")
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"scenario file {str(path)!r} is not valid TOML: {exc}") from None


def _without_none(data, key=""):
    """``data`` without the keys whose value is None, numpy values as Python ones; a None
    in a list is an error.

    TOML has no null.  In flexarm's settings None means "not set, take the default"
    (``controller.slow.s_gain``, the designed fuzzy gains before the design), and a key
    left out reads back as exactly that, so the resolved settings run again as written.
    """
    if isinstance(data, dict):
        return {str(k): _without_none(v, f"{key}.{k}" if key else str(k))
                for k, v in data.items() if v is not None}
    if isinstance(data, np.ndarray):
        data = data.tolist()
    if isinstance(data, list | tuple):
        if any(v is None for v in data):
            raise ValueError(f"{key} holds a None, which TOML cannot write")
        return [_without_none(v, key) for v in data]
    if isinstance(data, np.generic):
        return data.item()
    return data


def dumps_toml(data: dict) -> str:
    """Nested dict of scalars, strings and lists to TOML text (``tomli_w``), None left out.

    Values come before tables, and keys and strings are quoted and escaped as TOML needs
    (``docs/dependencies.md``: why tomli-w and not a writer of flexarm's own).
    """
    return tomli_w.dumps(_without_none(data)).rstrip("\n")
