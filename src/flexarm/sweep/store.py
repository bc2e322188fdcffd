"""The results store of a sweep: one SQLite row per finished run, safe against kills.

Why SQLite (see ``docs/sweeps.md``): each run is appended as one transaction, and SQLite's
journal makes a transaction all-or-nothing even when the process is killed with SIGKILL
in the middle of it, so a half-written row can never be read back.  Parquet files are
immutable once written: appending one run at a time means one file per run (or
rewriting a file), and a file cut short by a kill must be detected and dropped by hand.

Layout of ``results.sqlite``:

* ``meta(key, value)``: the sweep's definition hash and the store's format version;
* ``runs``: one row per point, ``idx`` the point index (PRIMARY KEY, so a point can be
  stored only once), its parameters, status, error and metrics (JSON) and the hash of
  the sweep definition it belongs to.

Only the parent process of a sweep writes; workers return their results to it, and
:class:`FolderLock` keeps a second sweep process (a ``--resume`` started while the first
still runs) out of the folder.
"""

from __future__ import annotations

import json
import math
import os
import sqlite3
import time
from dataclasses import dataclass
from pathlib import Path

from ..errors import ConfigError

__all__ = ["Store", "Row", "FolderLock", "STORE_NAME", "LOCK_NAME", "STATUSES"]

STORE_NAME = "results.sqlite"
LOCK_NAME = ".sweep.lock"
STATUSES = ("ok", "diverged", "error")
_FORMAT = "1"

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (
    key   TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS runs (
    idx         INTEGER PRIMARY KEY CHECK (idx >= 0),
    sweep_hash  TEXT NOT NULL,
    params      TEXT NOT NULL,
    status      TEXT NOT NULL CHECK (status IN ('ok', 'diverged', 'error')),
    error       TEXT,
    metrics     TEXT NOT NULL,
    elapsed_s   REAL,
    finished_at REAL NOT NULL,
    UNIQUE (sweep_hash, idx)
);
"""


def _clean(obj):
    """JSON-safe copy: non-finite floats become null (JSON has no NaN)."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if hasattr(obj, "item") and callable(obj.item):  # numpy scalars
        return _clean(obj.item())
    return obj


def _dumps(obj) -> str:
    return json.dumps(_clean(obj), sort_keys=True, allow_nan=False)


@dataclass(frozen=True)
class Row:
    """One stored run."""

    index: int
    params: dict
    status: str
    error: str | None
    metrics: dict
    elapsed_s: float | None


class Store:
    """The SQLite results store of one sweep (``DIR/results.sqlite``).

    Parameters
    ----------
    path : path
        The database file; created with its tables if missing.
    sweep_hash : str
        Hash of the sweep definition.  A store made for another definition is refused.
    """

    def __init__(self, path, sweep_hash: str):
        self.path = Path(path)
        self.sweep_hash = sweep_hash
        # autocommit mode: transactions are opened explicitly with BEGIN IMMEDIATE so
        # that exactly one run goes into each one
        self.conn = sqlite3.connect(self.path, isolation_level=None, timeout=30.0)
        try:
            self._setup()
        except BaseException:
            self.conn.close()
            raise

    def _setup(self) -> None:
        c = self.conn
        # WAL: a reader (a user peeking at a running sweep) never blocks the writer.
        # synchronous=NORMAL keeps every commit atomic and survives a killed process;
        # only a power cut can drop the last commits, and a missing row is simply run
        # again by --resume.
        c.execute("PRAGMA journal_mode=WAL")
        c.execute("PRAGMA synchronous=NORMAL")
        c.execute("BEGIN IMMEDIATE")
        try:
            # one statement at a time: executescript() would commit this transaction
            for stmt in _SCHEMA.split(";"):
                if stmt.strip():
                    c.execute(stmt)
            c.execute("INSERT OR IGNORE INTO meta VALUES ('sweep_hash', ?)", (self.sweep_hash,))
            c.execute("INSERT OR IGNORE INTO meta VALUES ('format', ?)", (_FORMAT,))
            stored = dict(c.execute("SELECT key, value FROM meta").fetchall())
            c.execute("COMMIT")
        except BaseException:
            c.execute("ROLLBACK")
            raise
        if stored["sweep_hash"] != self.sweep_hash:
            raise ConfigError(f"{self.path} holds the results of another sweep (definition "
                              f"{stored['sweep_hash'][:12]}, not {self.sweep_hash[:12]}); "
                              "choose another --out")
        if stored["format"] != _FORMAT:
            raise ConfigError(f"{self.path} has store format {stored['format']}; this "
                              f"flexarm reads format {_FORMAT}")

    def add(self, index: int, params: dict, status: str, error: str | None, metrics: dict,
            elapsed_s: float | None = None) -> None:
        """Store one finished run, in a transaction of its own.

        A second row for the same point is refused by the PRIMARY KEY (an
        ``sqlite3.IntegrityError``): it would mean a point was run twice.
        """
        if status not in STATUSES:
            raise ValueError(f"status must be one of {STATUSES}, not {status!r}")
        c = self.conn
        c.execute("BEGIN IMMEDIATE")
        try:
            c.execute("INSERT INTO runs (idx, sweep_hash, params, status, error, metrics, "
                      "elapsed_s, finished_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                      (int(index), self.sweep_hash, _dumps(params), status, error,
                       _dumps(metrics), elapsed_s, time.time()))
            c.execute("COMMIT")
        except BaseException:
            c.execute("ROLLBACK")
            raise

    def done(self) -> set[int]:
        """Indices of the points that have a row."""
        return {r[0] for r in self.conn.execute("SELECT idx FROM runs")}

    def count(self) -> int:
        return self.conn.execute("SELECT COUNT(*) FROM runs").fetchone()[0]

    def rows(self) -> list[Row]:
        """Every stored run, by point index."""
        cur = self.conn.execute("SELECT idx, params, status, error, metrics, elapsed_s "
                                "FROM runs ORDER BY idx")
        return [Row(i, json.loads(p), s, e, json.loads(m), t) for i, p, s, e, m, t in cur]

    def close(self) -> None:
        self.conn.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class FolderLock:
    """An exclusive lock on a sweep folder, held while one process runs the sweep.

    Two processes running the same sweep would both run the missing points and the second
    to finish a point would be refused by the PRIMARY KEY.  The lock is an ``flock`` on
    ``DIR/.sweep.lock``: the kernel releases it when its process ends, however it ends
    (SIGKILL included), so a killed sweep never leaves a stale lock behind.  Where
    ``fcntl`` does not exist (Windows) the folder is not locked.
    """

    def __init__(self, folder):
        self.path = Path(folder) / LOCK_NAME
        self._fd: int | None = None

    def acquire(self) -> None:
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX
            return
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.read(fd, 32).decode(errors="replace").strip() or "another process"
            os.close(fd)
            raise ConfigError(f"{self.path.parent} is in use by another flexarm sweep "
                              f"(pid {holder}); wait for it to finish or stop it") from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd = fd

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor drops the flock
            self._fd = None

    def __enter__(self):
        self.acquire()
        return self

    def __exit__(self, *exc):
        self.release()
