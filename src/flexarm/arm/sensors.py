r"""What a controller measures: the rig's sensors, or the ideal full state.

Two measurement models share one interface (``size``, ``labels``, ``exact``,
``linearize``, ``noise_array``, ``kernel``):

* :class:`SensorSet`, the rig of the paper's section II.  The measurement vector has one
  entry per channel, in the order the channels are given, in SI units:

  ================ ================================================== =========
  kind             reads                                              unit
  ================ ================================================== =========
  motor_encoder    motor shaft angle theta_M (before the gear)        rad
  joint_encoder    joint output angle theta_J (the MicroE encoder)    rad
  strain_gauge     surface bending strain (h/2) u'' at ``position``   1 (m/m)
  accelerometer    tip acceleration normal to the beam, inertial      m/s^2
  ================ ================================================== =========

  Defaults (:meth:`SensorSet.rig`): encoders of 2^17 (motor) and 2^20 (joint) counts per
  revolution, quantised (the reading is the count times the step, an error uniform over
  one step, variance step^2/12); a root strain gauge with 1 microstrain rms Gaussian
  noise and a full scale of 1 % strain; a tip accelerometer with 0.01 m/s^2 rms and a
  full scale of 500 m/s^2 (a reading clips there).  Noise is added before quantisation,
  as in an encoder or ADC chain, and drawn from ``numpy.random.default_rng(seed)``.
  The accelerometer reads the acceleration at the sample instant under the torque held
  over the sample before (:func:`flexarm.arm.outputs.tip_acceleration`).  ``delay = 1``
  applies each computed torque one sample late (a computation delay).
* :class:`Sensor`, the **ideal** full-state measurement y = x, for the paper's sections
  that assume it, with optional encoder quantisation of (theta_M, theta_J) and noise on
  every state.  Controllers that read modal coordinates need it, and no rig has it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..errors import ConfigError
from . import outputs
from .kernel import (
    CH_ACCELEROMETER,
    CH_JOINT_ENCODER,
    CH_MOTOR_ENCODER,
    CH_STRAIN,
    tip_kinematics,
)

__all__ = ["Sensor", "SensorSpec", "SensorSet", "SENSOR_KINDS", "RIG_DEFAULTS",
           "CH_MOTOR_ENCODER", "CH_JOINT_ENCODER", "CH_STRAIN", "CH_ACCELEROMETER"]

SENSOR_KINDS = ("motor_encoder", "joint_encoder", "strain_gauge", "accelerometer")
UNITS = {"motor_encoder": "rad", "joint_encoder": "rad", "strain_gauge": "1",
         "accelerometer": "m/s^2"}
#: channel codes of the compiled measurement (flexarm.sim.kernel)
_CODES = {"motor_encoder": CH_MOTOR_ENCODER, "joint_encoder": CH_JOINT_ENCODER,
          "strain_gauge": CH_STRAIN, "accelerometer": CH_ACCELEROMETER}

#: the rig's resolutions and noise (issue 12)
RIG_DEFAULTS = {
    "motor_encoder": {"counts_per_rev": 2**17, "noise_std": 0.0},
    "joint_encoder": {"counts_per_rev": 2**20, "noise_std": 0.0},
    # full scales: 1 % strain, twice what aluminium takes before it yields (a reading
    # beyond is not the beam's); +-50 g, a common range of a tip accelerometer
    "strain_gauge": {"noise_std": 1e-6, "position": 0.0, "full_scale": 0.01},
    "accelerometer": {"noise_std": 0.01, "full_scale": 500.0},
}


@dataclass(frozen=True)
class Sensor:
    """Ideal measurement: the full state, plus optional encoder quantisation and noise.

    ``quantization``: encoder resolution (rad) of (theta_M, theta_J); 0 = none.
    ``noise_std``: standard deviation added to every state (scalar or per state).
    """

    quantization: tuple[float, float] = (0.0, 0.0)
    noise_std: float | tuple[float, ...] = 0.0
    seed: int = 0

    ideal = True
    delay = 0

    def quant_array(self) -> np.ndarray:
        q = np.asarray(self.quantization, float).ravel()
        if q.size == 1:
            q = np.repeat(q, 2)
        if q.size != 2 or np.any(q < 0) or not np.all(np.isfinite(q)):
            raise ConfigError("simulation.quantization must be one or two values >= 0 (rad)")
        return q

    def noise_array(self, n_samples: int, n_states: int,
                    sample_time: float | None = None) -> np.ndarray:
        return self.noise_stream(sample_time, n_states).next(n_samples)

    def noise_stream(self, sample_time: float | None = None, n_states: int | None = None):
        """The state noise chunk by chunk (:class:`NoiseStream`'s interface)."""
        std = np.asarray(self.noise_std, float).ravel()
        if np.any(std < 0) or not np.all(np.isfinite(std)):
            raise ConfigError("simulation.noise_std must be >= 0")
        if np.any(std > 0) and std.size not in (1, n_states):
            raise ConfigError(f"simulation.noise_std needs 1 or {n_states} values")
        return _StateNoise(np.random.default_rng(self.seed), std, n_states,
                           bool(np.any(std > 0)))

    def labels(self, model) -> list[str]:
        return model.layout.names()

    def exact(self, model, x, tau_M=0.0, acc=None):
        return np.asarray(x).copy()

    def linearize(self, model, x0=None, tau_M: float = 0.0):
        ns = model.layout.size
        return np.eye(ns), np.zeros((ns, 1))

    def kernel(self, model, sample_time: float | None = None):
        """No channels: the compiled loop then measures the full state."""
        ns = model.layout.size
        return (np.zeros(0, dtype=np.int64), np.zeros((3, 0)), np.zeros((0, ns)),
                np.zeros(2 + 2 * model.n_modes + model.n_modes**2))


class _StateNoise:
    def __init__(self, rng, std, n_states, active):
        self.rng, self.std, self.n_states, self.active = rng, std, n_states, active

    def next(self, n: int) -> np.ndarray:
        if not self.active:
            return np.zeros((0, self.n_states))
        return self.rng.standard_normal((n, self.n_states)) * self.std


class NoiseStream:
    """A sensor set's seeded noise and injected faults, sample after sample
    (:meth:`SensorSet.noise_stream`): the Gaussian noise from ``default_rng(seed)``, each
    channel's outliers from streams of their own (their times and their signs apart), so
    that the rows do not depend on how a run is cut into chunks."""

    def __init__(self, sensors, faulty, sample_time):
        self.std = sensors.noise_std
        self.size = sensors.size
        self.channels = sensors.channels
        self.faulty = faulty
        self.sample_time = sample_time
        self.active = bool(np.any(self.std > 0) or faulty)
        self.k = 0
        self.rng = np.random.default_rng(sensors.seed)
        self.spikes = {i: (np.random.default_rng([sensors.seed, 1, i]),
                           np.random.default_rng([sensors.seed, 2, i])) for i in faulty}

    def next(self, n: int) -> np.ndarray:
        if not self.active:
            return np.zeros((0, self.size))
        noise = self.rng.standard_normal((n, self.size)) * self.std
        t = (self.k + np.arange(n)) * (self.sample_time or 0.0)
        for i in self.faulty:
            c = self.channels[i]
            if c.outlier_rate > 0 and c.outlier_size > 0:
                hits, signs = self.spikes[i]
                hit = hits.random(n) < c.outlier_rate * self.sample_time
                sign = np.where(signs.random(n) < 0.5, -1.0, 1.0)
                noise[hit, i] += sign[hit] * c.outlier_size
            for start, length in c.dropout:
                noise[(t >= start - 1e-12) & (t < start + length - 1e-12), i] = np.nan
        self.k += n
        return noise


@dataclass(frozen=True)
class SensorSpec:
    """One measurement channel.

    Parameters
    ----------
    kind : str
        One of :data:`SENSOR_KINDS`.
    counts_per_rev : int
        Encoder resolution (encoders only); 0 = not quantised.
    noise_std : float
        Standard deviation of additive Gaussian noise, in the channel's unit.
    position : float
        Strain gauge: distance of the gauge from the root, m (0 = at the root).
    full_scale : float
        The channel's range in its unit (inf: unbounded, the encoders' default): the
        reading clips there, and the controller's gate rejects a reading at or beyond it.

    Faults, injected for simulation (``docs/rig.md``, "Faults"): ``dropout``, pairs
    (start, duration) in s during which the channel reads NaN; ``stuck_at``, the time
    (s) from which it repeats its last reading (inf: never); ``saturation``, a bound the
    reading clips at that the controller is not told of (inf: none); ``outlier_rate``
    (1/s) spikes of +-``outlier_size``, seeded from the set's seed (a stream of their
    own: the noise is the same with and without them).
    """

    kind: str
    counts_per_rev: int = 0
    noise_std: float = 0.0
    position: float = 0.0
    full_scale: float = math.inf
    dropout: tuple = ()
    stuck_at: float = math.inf
    saturation: float = math.inf
    outlier_rate: float = 0.0
    outlier_size: float = 0.0

    def __post_init__(self):
        key = f"sensors.{self.kind}"
        if self.kind not in SENSOR_KINDS:
            raise ConfigError(f"{key} is not a known sensor; choose from "
                              + ", ".join(SENSOR_KINDS))
        if not (math.isfinite(self.noise_std) and self.noise_std >= 0):
            raise ConfigError(f"{key}.noise_std = {self.noise_std} is out of range: "
                              "must be >= 0")
        encoder = self.kind in ("motor_encoder", "joint_encoder")
        if isinstance(self.counts_per_rev, bool) or not isinstance(self.counts_per_rev, int) \
                or not 0 <= self.counts_per_rev <= 2**40:
            raise ConfigError(f"{key}.counts_per_rev = {self.counts_per_rev!r} is out of "
                              "range: a whole number from 0 (not quantised) to 2^40")
        if self.counts_per_rev and not encoder:
            raise ConfigError(f"{key}.counts_per_rev is for encoders only")
        if not (math.isfinite(self.position) and self.position >= 0):
            raise ConfigError(f"{key}.position = {self.position} is out of range: "
                              "must be >= 0 (m from the root)")
        if self.position and self.kind != "strain_gauge":
            raise ConfigError(f"{key}.position is for the strain gauge only")
        for name in ("full_scale", "saturation"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and v > 0 and not math.isnan(v)):
                raise ConfigError(f"{key}.{name} = {v!r} is out of range: must be > 0 "
                                  "(in the channel's unit; inf for none)")
        if not (isinstance(self.stuck_at, int | float) and self.stuck_at >= 0
                and not math.isnan(self.stuck_at)):
            raise ConfigError(f"{key}.stuck_at = {self.stuck_at!r} is out of range: must be "
                              ">= 0 (s; inf for never)")
        for name in ("outlier_rate", "outlier_size"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"{key}.{name} = {v!r} is out of range: must be >= 0")
        pairs = []
        for j, w in enumerate(self.dropout):
            if (not isinstance(w, list | tuple) or len(w) != 2
                    or not all(isinstance(v, int | float) and math.isfinite(v) for v in w)
                    or w[0] < 0 or w[1] <= 0):
                raise ConfigError(f"{key}.dropout[{j}] = {w!r} is out of range: must be "
                                  "[start >= 0, duration > 0] (s)")
            pairs.append((float(w[0]), float(w[1])))
        object.__setattr__(self, "dropout", tuple(pairs))

    @property
    def faulty(self) -> bool:
        """Whether any fault is injected on this channel."""
        return bool(self.dropout or math.isfinite(self.stuck_at)
                    or math.isfinite(self.saturation)
                    or (self.outlier_rate > 0 and self.outlier_size > 0))

    @property
    def resolution(self) -> float:
        """Quantisation step in the channel's unit (rad), 0 when not quantised."""
        return 2.0 * np.pi / self.counts_per_rev if self.counts_per_rev else 0.0

    @property
    def variance(self) -> float:
        """Measurement-error variance: quantisation step^2/12 plus the noise's."""
        return self.resolution**2 / 12.0 + self.noise_std**2

    @property
    def label(self) -> str:
        """The output this channel reads (the names of :mod:`flexarm.arm.outputs`)."""
        if self.kind == "strain_gauge":
            return "root_strain" if self.position == 0 else f"strain_at_{self.position:g}m"
        return {"motor_encoder": "theta_M", "joint_encoder": "theta_J",
                "accelerometer": "tip_acceleration"}[self.kind]


@dataclass(frozen=True)
class SensorSet:
    """An ordered set of measurement channels, the computation delay and the noise seed.

    Parameters
    ----------
    channels : tuple of SensorSpec
        The channels, in the order of the measurement vector.
    delay : int
        0 or 1: samples of computation delay (the torque computed from y_k is applied
        from t_{k+1}).
    seed : int
        Seed of the measurement noise.
    """

    channels: tuple = ()
    delay: int = 0
    seed: int = 0

    ideal = False

    def __post_init__(self):
        if len(self.channels) == 0:
            raise ConfigError("sensors.channels is empty; give at least one of "
                              + ", ".join(SENSOR_KINDS))
        kinds = [c.kind for c in self.channels]
        twice = sorted({k for k in kinds if kinds.count(k) > 1 and k != "strain_gauge"})
        if twice:
            raise ConfigError(f"sensors.channels lists {twice[0]} twice")
        if self.delay not in (0, 1):
            raise ConfigError(f"sensors.delay = {self.delay!r} is out of range: 0 or 1 "
                              "sample")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"sensors.seed = {self.seed!r} must be a whole number >= 0")

    @classmethod
    def rig(cls, kinds=SENSOR_KINDS, delay: int = 0, seed: int = 0, **overrides):
        """The rig's sensors at their default resolution and noise (a subset by ``kinds``).

        ``overrides``: ``{kind: {field: value}}``, e.g. ``strain_gauge={"position": 0.05}``.
        """
        for k in overrides:
            if k not in kinds:
                raise ConfigError(f"sensors.{k} is set but not among sensors.channels")
        return cls(tuple(SensorSpec(k, **{**RIG_DEFAULTS[k], **overrides.get(k, {})})
                         for k in kinds), delay, seed)

    @classmethod
    def from_settings(cls, table: dict) -> SensorSet:
        """From a resolved ``[sensors]`` table (:func:`flexarm.scenario.resolve`):
        ``channels``, one sub-table per channel, ``delay``, ``seed``."""
        return cls(tuple(SensorSpec(k, **table.get(k, {})) for k in table["channels"]),
                   table.get("delay", 0), table.get("seed", 0))

    @property
    def size(self) -> int:
        return len(self.channels)

    def design_view(self) -> SensorSet:
        """The set a controller is designed for: seed 0, no injected faults and no
        full-scale clip (a design does not depend on them; the runs do): the key of the
        design caches."""
        chans = tuple(replace(c, dropout=(), stuck_at=math.inf, saturation=math.inf,
                              outlier_rate=0.0, outlier_size=0.0, full_scale=math.inf)
                      for c in self.channels)
        return replace(self, channels=chans, seed=0)

    @property
    def name(self) -> str:
        """The set as named in messages: '{motor_encoder, strain_gauge}'."""
        return "{" + ", ".join(c.kind for c in self.channels) + "}"

    def labels(self, model=None) -> list[str]:
        return [c.label for c in self.channels]

    def units(self) -> list[str]:
        return [UNITS[c.kind] for c in self.channels]

    @property
    def resolution(self) -> np.ndarray:
        return np.array([c.resolution for c in self.channels])

    @property
    def noise_std(self) -> np.ndarray:
        return np.array([c.noise_std for c in self.channels])

    def covariance(self) -> np.ndarray:
        """Measurement-error covariance (diagonal): quantisation step^2/12 plus noise^2."""
        return np.diag([c.variance for c in self.channels])

    @property
    def needs_acceleration(self) -> bool:
        return any(c.kind == "accelerometer" for c in self.channels)

    # --- the measurement ------------------------------------------------------------
    def exact(self, model, x, tau_M=0.0, acc=None):
        """Noise-free measurement of state x on ``model`` under the held torque tau_M (or
        with the accelerations ``acc`` given, for the accelerometer).

        Works on complex input (complex step)."""
        x = np.asarray(x)
        out = []
        for c in self.channels:
            if c.kind == "motor_encoder":
                out.append(x[0])
            elif c.kind == "joint_encoder":
                out.append(x[1])
            elif c.kind == "strain_gauge":
                out.append(outputs.surface_strain(model, x, c.position))
            else:
                out.append(outputs.tip_acceleration(model, x, tau_M, acc=acc))
        return np.array(out, dtype=np.result_type(x, tau_M, float))

    def quantize(self, y) -> np.ndarray:
        y = np.array(y, dtype=float)
        r = self.resolution
        q = r > 0
        y[..., q] = np.round(y[..., q] / r[q]) * r[q]
        return y

    def measure(self, model, x, tau_M=0.0, noise=None) -> np.ndarray:
        """What the rig reads: exact value plus ``noise`` (one row of
        :meth:`noise_array`), then quantised."""
        y = self.exact(model, x, tau_M)
        if noise is not None and len(noise):
            y = y + noise
        return self.quantize(y)

    def noise_array(self, n_samples: int, n_states: int | None = None,
                    sample_time: float | None = None) -> np.ndarray:
        """Seeded noise of every sample, (n_samples, size); (0, size) without noise or
        faults.  The injected dropouts (NaN) and outliers are added here, sample k at
        t = k ``sample_time``."""
        return self.noise_stream(sample_time).next(n_samples)

    def noise_stream(self, sample_time: float | None = None) -> NoiseStream:
        """The same noise, drawn chunk by chunk (a long run's memory is then its chunk's,
        not its duration's): ``next(n)`` the next n samples' rows, the same as one
        :meth:`noise_array` of the whole run."""
        faulty = [i for i, c in enumerate(self.channels) if c.faulty]
        if faulty and sample_time is None:
            raise ConfigError("sensors: injected faults need the sample time")
        return NoiseStream(self, faulty, sample_time)

    def linearize(self, model, x0=None, tau_M: float = 0.0):
        """(C, D): y = C x + D tau_M to first order about (x0, tau_M), by complex step
        (the accelerometer's dependence goes through the model's accelerations)."""
        x0 = model.rest_state() if x0 is None else np.asarray(x0, float)
        h = 1e-30
        C = np.empty((self.size, x0.size))
        for j in range(x0.size):
            xc = x0.astype(complex)
            xc[j] += 1j * h
            C[:, j] = self.exact(model, xc, complex(tau_M)).imag / h
        D = (self.exact(model, x0.astype(complex), tau_M + 1j * h).imag / h).reshape(-1, 1)
        return C, D

    def kernel(self, model, sample_time: float | None = None):
        """(codes, chan, lin, ta) for the compiled measurement: channel codes,
        quantisation steps, the linear coefficient rows of the encoders and strain gauges
        (the accelerometer's row is unused: it is computed from the state's derivative),
        and the tip kinematics of :func:`flexarm.arm.kernel.tip_kinematics`.

        ``chan`` rows: 0 the quantisation step, 1 the bound the reading clips at (its
        full scale, or an injected saturation below it), 2 the sample from which the
        channel is stuck (-1: never), for ``sample_time`` (needed with ``stuck_at``)."""
        codes = np.array([_CODES[c.kind] for c in self.channels], dtype=np.int64)
        lin = np.zeros((self.size, model.layout.size))
        n = model.n_modes
        for i, c in enumerate(self.channels):
            if c.kind == "motor_encoder":
                lin[i, 0] = 1.0
            elif c.kind == "joint_encoder":
                lin[i, 1] = 1.0
            elif c.kind == "strain_gauge":
                lin[i, 2:2 + n] = 0.5 * model.params.thickness * model.modes.shape(
                    c.position, 2)
        chan = np.empty((3, self.size))
        chan[0] = self.resolution
        chan[1] = [min(c.full_scale, c.saturation) for c in self.channels]
        for i, c in enumerate(self.channels):
            if math.isfinite(c.stuck_at):
                if not sample_time:
                    raise ConfigError(f"sensors.{c.kind}.stuck_at needs the sample time")
                chan[2, i] = math.ceil(c.stuck_at / sample_time - 1e-9)
            else:
                chan[2, i] = -1.0
        return codes, chan, lin, tip_kinematics(model)
