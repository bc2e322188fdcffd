"""Joint-angle references theta*(t) with their first two derivatives."""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from .kernel import REF_NONE, REF_QUINTIC, REF_SINE, REF_TABLE, reference_value

__all__ = ["Reference", "Sine", "Quintic", "MoveSequence", "TableReference", "NoReference",
           "PlannedReference", "move_starts", "sequence_legs"]


@dataclass(frozen=True)
class Reference:
    """Base class: ``r, dr, ddr = ref(t)``; ``kernel()`` gives the compiled form."""

    def kernel(self):  # pragma: no cover - abstract
        raise NotImplementedError

    def __call__(self, t):
        rp, rtab = self.kernel()
        t = np.asarray(t, dtype=float)
        out = np.empty(t.shape + (3,))
        buf = np.empty(3)
        for idx, tt in np.ndenumerate(t):
            reference_value(float(tt), rp, rtab, buf)
            out[idx] = buf
        return out[..., 0], out[..., 1], out[..., 2]

    @property
    def move_end(self) -> float | None:
        """End time of a rest-to-rest move, None for a continuing reference."""
        return None


_EMPTY_TABLE = np.zeros((2, 4))


@dataclass(frozen=True)
class NoReference(Reference):
    def kernel(self):
        return np.array([REF_NONE, 0.0, 0.0, 0.0, 0.0]), _EMPTY_TABLE


@dataclass(frozen=True)
class Sine(Reference):
    """theta* = amplitude sin(2 pi frequency t + phase) + offset; the paper's is 2 sin(2 pi t)."""

    amplitude: float = 2.0
    frequency: float = 1.0
    phase: float = 0.0
    offset: float = 0.0

    def kernel(self):
        return (np.array([REF_SINE, self.amplitude, self.frequency, self.phase, self.offset]),
                _EMPTY_TABLE)


@dataclass(frozen=True)
class Quintic(Reference):
    """Rest-to-rest quintic move from ``start`` to ``end`` (rad), beginning at ``t0``."""

    start: float = 0.0
    end: float = 1.0
    t0: float = 0.0
    duration: float = 1.0

    def __post_init__(self):
        if not self.duration > 0:
            raise ConfigError(f"reference.duration = {self.duration} is out of range: "
                              "must be > 0 (s)")

    def kernel(self):
        return (np.array([REF_QUINTIC, self.start, self.end, self.t0, self.duration]),
                _EMPTY_TABLE)

    @property
    def move_end(self) -> float:
        return self.t0 + self.duration


def sequence_legs(waypoints, move_durations, holds) -> tuple[tuple, tuple, tuple]:
    """(waypoints, move durations, holds) of a sequence of moves as tuples of floats, one
    duration or hold standing for all (:class:`MoveSequence` checks the counts)."""
    w = tuple(float(v) for v in np.atleast_1d(waypoints))
    md = tuple(float(v) for v in np.atleast_1d(move_durations))
    hd = tuple(float(v) for v in np.atleast_1d(holds))
    n = len(w) - 1
    if len(md) == 1 and n > 1:
        md = md * n
    if len(hd) == 1 and n > 2:
        hd = hd * (n - 1)
    return w, md, hd


def move_starts(t0: float, durations, holds) -> list[float]:
    """The start time of each move of a sequence: move i lasts ``durations[i]`` s and is
    followed by a hold of ``holds[i]`` s."""
    out, t = [], float(t0)
    for i, T in enumerate(durations):
        out.append(t)
        t += float(T) + (float(holds[i]) if i < len(holds) else 0.0)
    return out


@dataclass(frozen=True)
class MoveSequence(Reference):
    """Quintic rest-to-rest moves through ``waypoints`` (rad), move i lasting
    ``move_durations[i]`` s, held ``holds[i]`` s before the next, from ``t0``; tabulated at
    ``dt`` for the compiled reference (a rig controller plans its own path through the
    same moves, :class:`flexarm.control.rig.RigTask`)."""

    waypoints: tuple = (0.0, 1.0)
    move_durations: tuple = (1.0,)
    holds: tuple = ()
    t0: float = 0.0
    dt: float = 1e-3

    def __post_init__(self):
        n = len(self.waypoints) - 1
        if n < 1 or len(self.move_durations) != n or len(self.holds) != n - 1:
            raise ConfigError(f"reference.waypoints ({len(self.waypoints)} angles), "
                              f"move_durations ({len(self.move_durations)}) and holds "
                              f"({len(self.holds)}): need N + 1 angles, N durations and "
                              "N - 1 holds for N >= 1 moves")
        if not all(T > 0 for T in self.move_durations):
            raise ConfigError(f"reference.move_durations = {list(self.move_durations)} is "
                              "out of range: each must be > 0 (s)")
        if not all(h >= 0 for h in self.holds):
            raise ConfigError(f"reference.holds = {list(self.holds)} is out of range: each "
                              "must be >= 0 (s)")

    @property
    def move_times(self) -> tuple:
        starts = move_starts(self.t0, self.move_durations, self.holds)
        return tuple((t, t + T) for t, T in zip(starts, self.move_durations, strict=True))

    @property
    def start(self) -> float:
        return float(self.waypoints[0])

    @property
    def end(self) -> float:
        return float(self.waypoints[-1])

    @property
    def move_end(self) -> float:
        return self.move_times[-1][1]

    def kernel(self):
        t = np.arange(0.0, self.move_end + self.dt, self.dt)
        r = np.full(t.size, self.start)
        dr = np.zeros(t.size)
        ddr = np.zeros(t.size)
        legs = zip(self.waypoints[:-1], self.waypoints[1:], strict=True)
        for (a, b), (ts, te) in zip(legs, self.move_times, strict=True):
            T = te - ts
            s = np.clip((t - ts) / T, 0.0, 1.0)
            on = (t >= ts) & (t <= te)
            r[t >= ts] = a + (b - a) * (10 * s**3 - 15 * s**4 + 6 * s**5)[t >= ts]
            dr[on] = ((b - a) / T * (30 * s**2 - 60 * s**3 + 30 * s**4))[on]
            ddr[on] = ((b - a) / T**2 * (60 * s - 180 * s**2 + 120 * s**3))[on]
        return np.array([REF_TABLE, 0.0, 0.0, 0.0, 0.0]), np.column_stack([t, r, dr, ddr])


@dataclass(frozen=True)
class TableReference(Reference):
    """Tabulated reference, linearly interpolated; derivatives by finite differences if absent."""

    table: np.ndarray = field(repr=False, default_factory=lambda: _EMPTY_TABLE)
    source: str = ""

    def kernel(self):
        return np.array([REF_TABLE, 0.0, 0.0, 0.0, 0.0]), self.table

    @classmethod
    def from_csv(cls, path, key: str = "reference.file") -> TableReference:
        """Columns ``t, theta`` and optionally ``dtheta, ddtheta`` (rad, rad/s, rad/s^2)."""
        cols = read_csv_columns(path, key, required=("t", "theta"))
        t = cols["t"]
        r = cols["theta"]
        dr = cols.get("dtheta")
        if dr is None:
            dr = np.gradient(r, t)
        ddr = cols.get("ddtheta")
        if ddr is None:
            ddr = np.gradient(dr, t)
        return cls(np.column_stack([t, r, dr, ddr]), str(path))


@dataclass(frozen=True)
class PlannedReference(TableReference):
    """A planned hub path (a feedforward plan's), tabulated at the controller's samples.

    For a rest-to-rest move ``start``, ``end`` (rad) and ``t_move_end`` (s) make the
    rest-to-rest metrics apply (``move_times`` for a sequence of moves); ``sine`` names
    the periodic reference the plan joins.
    """

    start: float | None = None
    end: float | None = None
    t_move_end: float | None = None
    sine: Sine | None = None
    #: a sequence's moves, (start time, end time) each: the metrics take the residual
    #: after every move, up to the next one's start
    move_times: tuple | None = None
    #: a move's planned tip deflection (m) at the samples k planned_dt, held after the
    #: last: the metrics measure the run's tip against it
    planned_tip: np.ndarray | None = field(default=None, repr=False, compare=False)
    planned_dt: float | None = None

    @classmethod
    def from_path(cls, path, t, source: str = "", **kw) -> PlannedReference:
        """The path's angle, rate and acceleration at the times ``t``."""
        jets = path.jet(np.asarray(t, float), 2)
        return cls(np.column_stack([t, jets[0], jets[1], jets[2]]), source, **kw)

    @property
    def move_end(self) -> float | None:
        return self.t_move_end

    def kernel(self):
        """The table; a plan that joins a sine repeats the sine's last period past it."""
        period = 1.0 / self.sine.frequency if self.sine is not None else 0.0
        return np.array([REF_TABLE, period, 0.0, 0.0, 0.0]), self.table


def read_csv_columns(path, key: str, required=("t",)) -> dict[str, np.ndarray]:
    """Read a numeric CSV with a header into columns; one-line errors naming ``key``."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{key} = {str(path)!r}: file not found")
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    rows = [r for r in rows if r and any(c.strip() for c in r)]
    if len(rows) < 3:
        raise ConfigError(f"{key} = {str(path)!r} needs a header and at least 2 rows")
    header = [h.strip() for h in rows[0]]
    for name in required:
        if name not in header:
            raise ConfigError(f"{key} = {str(path)!r} lacks column {name!r}; "
                              f"needs columns {', '.join(required)}")
    try:
        data = np.array([[float(c) for c in r] for r in rows[1:]])
    except ValueError as exc:
        raise ConfigError(f"{key} = {str(path)!r} has a non-numeric entry ({exc})") from None
    if data.shape[1] != len(header):
        raise ConfigError(f"{key} = {str(path)!r}: rows do not match the header")
    if not np.all(np.isfinite(data)):
        raise ConfigError(f"{key} = {str(path)!r} has a non-finite value")
    t = data[:, header.index("t")]
    if np.any(np.diff(t) <= 0):
        raise ConfigError(f"{key} = {str(path)!r}: column t must be strictly increasing")
    return {h: data[:, i] for i, h in enumerate(header)}
