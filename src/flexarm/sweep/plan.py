"""Robustness sweeps: a scenario run over a grid or a Monte Carlo sample of its settings.

A sweep is defined by a scenario file and a list of varied settings, each a dotted
scenario key (``arm.tip_mass``, ``disturbance.amplitude``, ``controller.slow.lambda``):

* ``--vary KEY=LO:HI:N``: N evenly spaced values from LO to HI; several make a grid
  (their Cartesian product, the first key varying slowest);
* ``--sample KEY=uniform(LO,HI)`` or ``KEY=normal(MU,SIGMA)``: ``--samples`` random
  draws from ``numpy.random.default_rng(seed)``.  With a grid too, every grid point is
  run with the same draws (common random numbers: grid values are compared on the same
  samples).

The *plant* takes the varied ``arm.*`` values while the *controller* keeps the nominal
model: the scenario's ``controller.model`` (the arm the controller is designed on, by
default a copy of ``[arm]``) is pinned to its nominal value before the point's values
are set, and so is the rig feedforward's nominal stiffness curve
(``controller.rig.stiffness_curve``) when ``drive.*`` keys vary.  That is the point of a
robustness sweep: one controller, designed once on the
arm one believes in, against the arms it may meet.  Varying ``controller.model.*`` or
any other ``controller.*`` key changes the controller.

With ``redesign`` (``--redesign``) the pin is left out, so the controller is designed
afresh at every point on that point's ``[arm]`` and task, exactly as a plain scenario
with those values would be: ``controller.model`` keys the scenario does not set are the
point's arm, and keys it sets explicitly stay as it sets them.  That answers another
question, whether the *design rules* hold over a family of arms (every length of a
product line, every payload a customer fits), rather than whether one controller copes
with an arm it was not designed on.  It is part of the definition (and of its hash), so
a folder is never resumed with the other setting; it is left out of the hash when off,
so the hashes of sweeps without it, and of folders made before it existed, are
unchanged.  A design that simulates (the rig move's closed-loop plan) is kept in
:mod:`flexarm._design_cache`, so a repeated point or a resumed sweep does not pay it
again.

:func:`plan_sweep` checks a definition (every key is validated by
:func:`flexarm.scenario.resolve`, so a bad key or value gives the usual one-line
:class:`ConfigError`) and :func:`run_sweep` runs it into a folder::

    DIR/sweep.json       the definition and the sampled values (written first)
    DIR/results.sqlite   one row per finished run (see flexarm.sweep.store)
    DIR/results.csv      the same as a flat table
    DIR/summary.md       statistics, plots and the worst cases
    DIR/worst/case_K.toml  a ready-to-run scenario for each worst case
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import re
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ConfigError

__all__ = ["Vary", "Sample", "SweepDefinition", "SweepPlan", "parse_vary", "parse_sample",
           "plan_sweep", "PLAN_NAME"]

PLAN_NAME = "sweep.json"
MAX_POINTS = 10_000_000
_PLAN_FORMAT = 1

_KEY = r"[A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*)+"
_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_VARY_RE = re.compile(rf"^\s*({_KEY})\s*=\s*({_NUMBER})\s*:\s*({_NUMBER})\s*:\s*(\d+)\s*$")
_SAMPLE_RE = re.compile(rf"^\s*({_KEY})\s*=\s*(uniform|normal)\s*\(\s*({_NUMBER})\s*,"
                        rf"\s*({_NUMBER})\s*\)\s*$")


@dataclass(frozen=True)
class Vary:
    """A grid axis: ``n`` evenly spaced values of ``key`` from ``lo`` to ``hi``."""

    key: str
    lo: float
    hi: float
    n: int

    def values(self) -> np.ndarray:
        return np.linspace(self.lo, self.hi, self.n)

    def __str__(self) -> str:
        return f"{self.key}={self.lo:g}:{self.hi:g}:{self.n}"


@dataclass(frozen=True)
class Sample:
    """A Monte Carlo draw of ``key``: ``uniform(a, b)`` or ``normal(a = mu, b = sigma)``."""

    key: str
    dist: str
    a: float
    b: float

    def draw(self, rng: np.random.Generator, n: int) -> np.ndarray:
        if self.dist == "uniform":
            return rng.uniform(self.a, self.b, n)
        return rng.normal(self.a, self.b, n)

    def probes(self) -> tuple[float, ...]:
        """Values checked before the sweep starts (the support's ends, or the mean)."""
        return (self.a, self.b) if self.dist == "uniform" else (self.a,)

    def __str__(self) -> str:
        return f"{self.key}={self.dist}({self.a:g},{self.b:g})"


def parse_vary(text: str) -> Vary:
    """``KEY=LO:HI:N`` -> :class:`Vary` (a :class:`ConfigError` naming the option if bad)."""
    m = _VARY_RE.match(text)
    if not m:
        raise ConfigError(f"--vary {text!r} is not KEY=LO:HI:N (e.g. arm.tip_mass=0.1:0.3:5)")
    key, lo, hi, n = m.group(1), float(m.group(2)), float(m.group(3)), int(m.group(4))
    if n < 1:
        raise ConfigError(f"--vary {text!r}: N = {n} is out of range: must be >= 1")
    if n == 1 and lo != hi:
        raise ConfigError(f"--vary {text!r}: N = 1 gives one value; make LO = HI or N >= 2")
    return Vary(key, lo, hi, n)


def parse_sample(text: str) -> Sample:
    """``KEY=uniform(LO,HI)`` or ``KEY=normal(MU,SIGMA)`` -> :class:`Sample`."""
    m = _SAMPLE_RE.match(text)
    if not m:
        raise ConfigError(f"--sample {text!r} is not KEY=uniform(LO,HI) or "
                          "KEY=normal(MU,SIGMA) (e.g. arm.tip_mass=uniform(0.1,0.3))")
    key, dist, a, b = m.group(1), m.group(2), float(m.group(3)), float(m.group(4))
    if dist == "uniform" and not a <= b:
        raise ConfigError(f"--sample {text!r}: uniform needs LO <= HI")
    if dist == "normal" and b < 0:
        raise ConfigError(f"--sample {text!r}: normal needs SIGMA >= 0")
    return Sample(key, dist, a, b)


@dataclass(frozen=True)
class SweepDefinition:
    """Everything that decides a sweep's points and results (what its hash covers).

    ``scenario_text`` is the scenario file's content, not its path: editing the file
    makes it another sweep.  ``samples`` and ``seed`` are 0 and None without ``sample``.
    """

    scenario_text: str
    vary: tuple[Vary, ...] = ()
    sample: tuple[Sample, ...] = ()
    samples: int = 0
    seed: int | None = None
    redesign: bool = False

    def to_dict(self) -> dict:
        return {"scenario_text": self.scenario_text,
                "vary": [asdict(v) for v in self.vary],
                "sample": [asdict(s) for s in self.sample],
                "samples": self.samples, "seed": self.seed, "redesign": self.redesign}

    @classmethod
    def from_dict(cls, d: dict) -> SweepDefinition:
        # a plan written before --redesign existed has no such field: it kept the nominal
        # controller model
        redesign = d.get("redesign", False)
        if not isinstance(redesign, bool):
            raise TypeError(f"redesign = {redesign!r} is not true or false")
        return cls(d["scenario_text"], tuple(Vary(**v) for v in d["vary"]),
                   tuple(Sample(**s) for s in d["sample"]), d["samples"], d["seed"],
                   redesign)

    @property
    def hash(self) -> str:
        d = self.to_dict()
        if not d["redesign"]:
            # hashed as before the option existed: those sweeps' folders still resume
            del d["redesign"]
        text = json.dumps(d, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()

    def differences(self, other: SweepDefinition) -> list[str]:
        """What differs from ``other``, in the words of the command line."""
        a, b = self.to_dict(), other.to_dict()
        names = {"scenario_text": "the scenario file's content", "vary": "--vary",
                 "sample": "--sample", "samples": "--samples", "seed": "--seed",
                 "redesign": "--redesign"}
        return [names[k] for k in names if a[k] != b[k]]

    @property
    def keys(self) -> list[str]:
        return [v.key for v in self.vary] + [s.key for s in self.sample]


# --- dotted keys in a raw scenario dict ---------------------------------------------------

def _get(d: dict, key: str):
    for part in key.split("."):
        if not isinstance(d, dict) or part not in d:
            return None
        d = d[part]
    return d


def _set(raw: dict, key: str, value) -> None:
    parts = key.split(".")
    d = raw
    for i, part in enumerate(parts[:-1]):
        nxt = d.setdefault(part, {})
        if not isinstance(nxt, dict):
            raise ConfigError(f"{'.'.join(parts[:i + 1])} is not a table, so {key} cannot be set")
        d = nxt
    d[parts[-1]] = value


def _int_value(v: float) -> int:
    # round half up: Python's round() sends 2.5 to 2 and 3.5 to 4
    return int(math.floor(v + 0.5))


@dataclass
class SweepPlan:
    """A checked sweep: its definition, the nominal scenario and every point's values.

    Attributes
    ----------
    definition : SweepDefinition
    scenario_path : Path
        The scenario file (its folder resolves relative paths in it).
    raw : dict
        The scenario as read, with ``controller.model`` pinned to the nominal arm when an
        ``arm.*`` key is varied and ``definition.redesign`` is off; each point sets its
        values into a copy.
    axes : list of list of float
        The grid values of each ``--vary``.
    draws : list of list of float
        ``samples`` rows of the ``--sample`` values (empty without Monte Carlo).
    integer_keys : set of str
        Keys of whole-number settings (``model.n_modes``): their values are rounded.
    """

    definition: SweepDefinition
    scenario_path: Path
    raw: dict
    axes: list = field(default_factory=list)
    draws: list = field(default_factory=list)
    integer_keys: set = field(default_factory=set)

    @property
    def hash(self) -> str:
        return self.definition.hash

    @property
    def base_dir(self) -> Path:
        return self.scenario_path.parent.resolve()

    @property
    def keys(self) -> list[str]:
        return self.definition.keys

    @property
    def redesign(self) -> bool:
        """Whether the controller is designed afresh on each point's arm and task."""
        return self.definition.redesign

    @property
    def monte_carlo(self) -> bool:
        return bool(self.definition.sample)

    @property
    def grid_size(self) -> int:
        return math.prod(len(a) for a in self.axes)

    @property
    def n_points(self) -> int:
        return self.grid_size * (len(self.draws) if self.monte_carlo else 1)

    def params(self, index: int) -> dict:
        """The varied values of point ``index`` (grid-major: its draws are consecutive)."""
        if not 0 <= index < self.n_points:
            raise IndexError(f"point {index} is not in 0..{self.n_points - 1}")
        g, s = divmod(index, len(self.draws)) if self.monte_carlo else (index, None)
        out = {}
        if self.axes:
            where = np.unravel_index(g, [len(a) for a in self.axes])
            for k, (v, j) in enumerate(zip(self.definition.vary, where, strict=True)):
                out[v.key] = float(self.axes[k][int(j)])
        if s is not None:
            for k, sm in enumerate(self.definition.sample):
                out[sm.key] = float(self.draws[s][k])
        return {k: (_int_value(v) if k in self.integer_keys else v) for k, v in out.items()}

    def point_raw(self, params: dict) -> dict:
        """The raw scenario of a point: the nominal one with ``params`` set."""
        raw = copy.deepcopy(self.raw)
        for k, v in params.items():
            _set(raw, k, v)
        return raw

    def job(self, index: int) -> dict:
        """What a worker needs to run point ``index`` (small and picklable)."""
        return {"index": index, "raw": self.point_raw(self.params(index)),
                "base_dir": str(self.base_dir)}

    def to_json(self) -> dict:
        from .._version import __version__

        return {"format": _PLAN_FORMAT, "kind": "flexarm sweep", "sweep_hash": self.hash,
                "definition": self.definition.to_dict(),
                "scenario_path": str(self.scenario_path.resolve()),
                "n_points": self.n_points, "keys": self.keys, "axes": self.axes,
                "draws": self.draws, "integer_keys": sorted(self.integer_keys),
                "flexarm_version": __version__, "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}


def _check_key(raw: dict, nominal: dict, base_dir: Path, key: str, probes, resolve) -> bool:
    """Check that ``key`` is a numeric setting the scenario uses and that takes each probe.

    The schema itself judges each value (so its errors name the key as usual).  Returns
    True for a whole-number setting (``model.n_modes``), whose values the sweep rounds.
    """
    current = _get(nominal, key)
    is_int = isinstance(current, int) and not isinstance(current, bool)
    for v in probes:
        value = _int_value(v) if is_int else float(v)
        trial = copy.deepcopy(raw)
        _set(trial, key, value)
        got = _get(resolve(trial, base_dir), key)
        if got is None:
            # resolve drops settings the scenario does not use (reference.amplitude of a
            # quintic reference): sweeping one would silently change nothing
            raise ConfigError(f"{key} is not used by this scenario, so sweeping it would "
                              "change nothing")
        if isinstance(got, bool) or not isinstance(got, int | float):
            raise ConfigError(f"{key} is a {type(got).__name__} setting; only numeric "
                              "settings can be swept")
        if not math.isclose(float(got), float(value), rel_tol=1e-12, abs_tol=0.0):
            raise ConfigError(f"{key} has no effect in this scenario (set to {value:g}, it "
                              f"resolves to {got:g})")
    return is_int


def plan_sweep(scenario, vary=(), sample=(), samples: int | None = None,
               seed: int | None = None, redesign: bool = False) -> SweepPlan:
    """Check a sweep definition against its scenario and draw its samples.

    Parameters
    ----------
    scenario : path
        Scenario TOML file.
    vary : sequence of Vary or str
        Grid axes (``"KEY=LO:HI:N"`` strings are parsed).
    sample : sequence of Sample or str
        Monte Carlo distributions (``"KEY=uniform(LO,HI)"`` strings are parsed).
    samples : int, optional
        Monte Carlo draws (default 100 when ``sample`` is given).
    seed : int, optional
        Seed of ``numpy.random.default_rng`` (default 0).
    redesign : bool
        False (the default): the controller keeps the nominal model at every point, only
        the plant takes the varied ``arm.*`` values.  True: the controller is designed
        afresh at every point on that point's arm and task, as the scenario with the
        point's values set would design it (``controller.model`` keys the scenario sets
        explicitly stay as set).  Without a varied ``arm.*`` key the two are the same.

    Raises
    ------
    ConfigError
        A malformed option, an unknown or non-numeric key, a key given twice, a value the
        scenario schema refuses, or a nominal scenario that cannot be built.
    """
    from ..io.tomlfile import load_toml
    from ..scenario import build, resolve

    if not isinstance(redesign, bool):
        raise ConfigError(f"redesign = {redesign!r} is out of range: allowed true or false")
    vary = tuple(parse_vary(v) if isinstance(v, str) else v for v in vary)
    sample = tuple(parse_sample(s) if isinstance(s, str) else s for s in sample)
    if not vary and not sample:
        raise ConfigError("nothing to sweep: give at least one --vary KEY=LO:HI:N or "
                          "--sample KEY=uniform(LO,HI)")
    if sample:
        samples = 100 if samples is None else samples
        seed = 0 if seed is None else seed
        if samples < 1:
            raise ConfigError(f"--samples = {samples} is out of range: must be >= 1")
        if not 0 <= seed < 2**63:
            raise ConfigError(f"--seed = {seed} is out of range: allowed 0 to 2**63 - 1")
    else:
        if samples is not None:
            raise ConfigError("--samples needs at least one --sample KEY=uniform(LO,HI)")
        if seed is not None:
            raise ConfigError("--seed needs at least one --sample KEY=uniform(LO,HI)")
        samples, seed = 0, None
    keys = [v.key for v in vary] + [s.key for s in sample]
    for k in keys:
        if keys.count(k) > 1:
            raise ConfigError(f"{k} is varied twice; give each key once")
    path = Path(scenario)
    if not path.is_file():
        raise ConfigError(f"scenario file {str(path)!r} not found")
    text = path.read_text()
    raw = load_toml(path)
    base_dir = path.parent
    nominal = resolve(raw, base_dir)
    if not redesign and any(k.startswith("arm.") for k in keys):
        # the controller is designed on the nominal arm whatever the plant's arm is
        # (with redesign, resolve fills controller.model from each point's [arm])
        raw.setdefault("controller", {})
        if not isinstance(raw["controller"], dict):
            raise ConfigError("controller must be a table")
        raw["controller"]["model"] = copy.deepcopy(nominal["controller"]["model"])
    rig = nominal["controller"].get("rig")
    if not redesign and rig is not None and any(k.startswith("drive.") for k in keys):
        # likewise the drive's nominal stiffness curve, which the rig feedforward inverts
        raw.setdefault("controller", {})
        raw["controller"].setdefault("rig", {})
        raw["controller"]["rig"]["stiffness_curve"] = copy.deepcopy(rig["stiffness_curve"])
    integer_keys = set()
    for v in vary:
        if _check_key(raw, nominal, base_dir, v.key, sorted({v.lo, v.hi}), resolve):
            integer_keys.add(v.key)
    for s in sample:
        if _check_key(raw, nominal, base_dir, s.key, s.probes(), resolve):
            integer_keys.add(s.key)
    n_grid = math.prod(v.n for v in vary)
    n_points = n_grid * (samples if sample else 1)
    if n_points > MAX_POINTS:
        raise ConfigError(f"the sweep has {n_points} points; at most {MAX_POINTS} are allowed")
    # a nominal scenario that cannot be built (missing torque file, failed design) would
    # fail at every point: refuse it now rather than record it n_points times
    build(resolve(raw, base_dir))
    definition = SweepDefinition(text, vary, sample, samples, seed, redesign)
    axes = [v.values().tolist() for v in vary]
    draws: list = []
    if sample:
        rng = np.random.default_rng(seed)
        # one column per key, in the order given: adding a key does not change the
        # draws of the keys before it
        cols = [s.draw(rng, samples) for s in sample]
        draws = np.column_stack(cols).tolist()
    return SweepPlan(definition, path, raw, axes, draws, integer_keys)
