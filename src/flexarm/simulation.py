"""Sampled-data closed-loop simulation: plant, controller, integrator and recorder.

The controller runs every ``sample_time`` on the measured state and its torque is held
(zero-order hold) while the plant is integrated with fixed-step RK4.  The step is derived
from the fastest mode of the plant: ``n_sub = ceil(Ts * omega_max / omega_h)`` substeps per
sample, with ``omega_h = 0.5`` by default (11 substeps per ms at n = 2).  At that step RK4
damps the top (gear) mode by about ``(omega h)^6 / 144 = 1e-4`` per step.  Against DOP853
at rtol 1e-10 (``tests/test_integrator.py``) the default step is accurate to about 1e-6 of
peak on the joint angle and tip deflection in open loop (measured 4e-8 and 4e-7) and in
the re-tuned closed loop, and to about 4e-4 with a stiff continuous-time fast feedback at
Ts = 0.2 ms; the model's
own error against a geometrically exact beam is about 1e-3 (``docs/fidelity.md``).
Halving omega_h cuts the integration error by 16.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import _control_kernel as ck
from . import _plant_kernel as pk
from ._loop_kernel import STATUS_OK, closed_loop, reference_value
from .controllers import Controller, _Compiled
from .errors import ConfigError, SimulationDiverged
from .model import ArmModel

__all__ = ["FlexiblePlant", "RigidPlant", "Disturbance", "RK4", "Recorder", "Sensor",
           "SimulationResult", "simulate", "DISTURBANCE_ENTRIES"]

DISTURBANCE_ENTRIES = {"acceleration": pk.ENTRY_ACCELERATION,
                       "joint_torque": pk.ENTRY_JOINT, "motor_torque": pk.ENTRY_MOTOR}


class _Plant:
    rigid = False

    def __init__(self, model: ArmModel):
        self.model = model

    @property
    def name(self) -> str:
        return "rigid" if self.rigid else "flexible"

    @property
    def state_size(self) -> int:
        return self.model.layout.size

    def arrays(self):
        """(sp, h, w2, mc, C, pm, pphi, pD, pb, pS, wk, nm) for the compiled kernels.

        ``pm``, ``pphi``, ``pD`` are the mass points of the ``"stiffened"`` model
        (:attr:`ArmModel.kernel_points`; empty otherwise), ``pb``, ``pS`` its quartic
        bending energy (:attr:`ArmModel.kernel_bending`: bending points or their
        compressed form, one of them empty; both empty otherwise) and ``wk`` the kernel's
        scratch space, ``nm`` the size marker (``_plant_kernel.size_marker``).  Build one
        tuple per simulation: the kernel writes into ``wk``.
        """
        m = self.model
        p = m.params
        n = m.n_modes
        sp = np.zeros(pk.SP_SIZE)
        sp[pk.SP_JM] = p.motor_inertia
        sp[pk.SP_K] = p.gear_stiffness
        sp[pk.SP_N] = p.gear_ratio
        sp[pk.SP_I0] = m.I0
        sp[pk.SP_CJ] = p.joint_damping
        sp[pk.SP_CM] = p.motor_damping
        sp[pk.SP_MS] = m.slow_inertia
        sp[pk.SP_RIGID] = 1.0 if self.rigid else 0.0
        sp[pk.SP_HH] = float(m.h @ m.h)
        exact = m.foreshortened and not self.rigid
        sp[pk.SP_EXACT] = 1.0 if exact else 0.0
        if exact:
            pm, pphi, pD = (np.ascontiguousarray(a, dtype=float) for a in m.kernel_points)
            pb, pS = (np.ascontiguousarray(a, dtype=float) for a in m.kernel_bending)
        else:
            pm, pphi, pD = np.zeros(0), np.zeros((0, n)), np.zeros((0, n, n))
            pb, pS = np.zeros((0, 2 * n + 1)), np.zeros((0, n, n))
        return (sp, m.h.copy(), m.omega2.copy(), m.modal_c.copy(),
                np.ascontiguousarray(m.C), pm, pphi, pD, pb, pS,
                np.zeros(pk.scratch_size(n)), pk.size_marker(n))

    def rhs(self, t, x, tau_m, disturbance=None):
        """dx/dt through the compiled kernel (for tests and solve_ivp references)."""
        d = Disturbance() if disturbance is None else disturbance
        out = np.empty(self.state_size)
        pk.rhs(float(t), np.asarray(x, float), float(tau_m), *self.arrays(), d.kernel(),
               d.entry_code, out)
        return out

    @property
    def max_frequency(self) -> float:
        if self.rigid:
            return 0.0
        # margin for the stiffening of the top mode at speed is negligible (< 0.1 %)
        return self.model.max_frequency


class FlexiblePlant(_Plant):
    """The full nonlinear n-mode plant of :class:`ArmModel`."""


class RigidPlant(_Plant):
    """The slow model (eq. 22): rigid arm with the motor inertia reflected, q = 0."""

    rigid = True


@dataclass(frozen=True)
class Disturbance:
    """E(t) = amplitude sin(frequency t + phase) + offset at an explicit entry point.

    ``entry``: ``"acceleration"`` (the lumped uncertainty of eqs. 28-29: it adds E to the
    joint acceleration of the slow model; on the flexible plant it enters as the motor
    torque M_s E / N that gives the rigid arm that acceleration), ``"joint_torque"`` (N m
    on the hub) or ``"motor_torque"`` (N m on the rotor).  ``frequency`` is in rad/s.
    """

    amplitude: float = 0.0
    frequency: float = 1.0
    phase: float = 0.0
    offset: float = 0.0
    entry: str = "acceleration"

    def __post_init__(self):
        if self.entry not in DISTURBANCE_ENTRIES:
            raise ConfigError(f"disturbance.entry = {self.entry!r} is not allowed; choose one "
                              "of " + ", ".join(DISTURBANCE_ENTRIES))
        for key in ("amplitude", "frequency", "phase", "offset"):
            v = getattr(self, key)
            if not math.isfinite(v):
                raise ConfigError(f"disturbance.{key} = {v} is not finite")

    @property
    def entry_code(self) -> int:
        return DISTURBANCE_ENTRIES[self.entry]

    @property
    def active(self) -> bool:
        return self.amplitude != 0.0 or self.offset != 0.0

    def kernel(self) -> np.ndarray:
        kind = 1.0 if self.active else 0.0
        return np.array([kind, self.amplitude, self.frequency, self.phase, self.offset])

    def __call__(self, t):
        return self.amplitude * np.sin(self.frequency * np.asarray(t) + self.phase) + self.offset

    @property
    def bound(self) -> float:
        return abs(self.amplitude) + abs(self.offset)


@dataclass(frozen=True)
class RK4:
    """Fixed-step classical RK4 between samples, step set by the fastest mode.

    ``omega_h``: the largest omega_max * h allowed.  ``min_substeps`` applies to
    plants without fast modes (the rigid model).
    """

    omega_h: float = 0.5
    min_substeps: int = 4

    def __post_init__(self):
        if not 0.0 < self.omega_h <= 2.0:
            raise ConfigError(f"simulation.omega_h = {self.omega_h} is out of range: "
                              "must be > 0 and <= 2 (RK4 is unstable beyond 2.8)")
        if not 1 <= self.min_substeps <= 100000:
            raise ConfigError(f"simulation.min_substeps = {self.min_substeps} is out of range: "
                              "allowed 1 to 100000")

    def substeps(self, plant: _Plant, sample_time: float) -> int:
        return max(self.min_substeps,
                   math.ceil(sample_time * plant.max_frequency / self.omega_h - 1e-9))


@dataclass(frozen=True)
class Recorder:
    """Record the state at ``rate`` Hz (a multiple or divisor of the sample rate)."""

    rate: float = 1000.0

    def __post_init__(self):
        if not (math.isfinite(self.rate) and self.rate > 0):
            raise ConfigError(f"simulation.record_rate = {self.rate} is out of range: "
                              "must be > 0 (Hz)")

    def layout(self, sample_time: float, n_sub: int):
        """(n_sub adjusted, record every this many substeps)."""
        per_sample = self.rate * sample_time
        if per_sample <= 1.0 + 1e-9:
            every = round(1.0 / per_sample)
            if abs(every * per_sample - 1.0) > 1e-6:
                raise ConfigError(f"simulation.record_rate = {self.rate:g} Hz must divide the "
                                  f"sample rate {1 / sample_time:g} Hz or be a multiple of it")
            return n_sub, every * n_sub
        k = round(per_sample)
        if abs(k - per_sample) > 1e-6:
            raise ConfigError(f"simulation.record_rate = {self.rate:g} Hz must be a multiple of "
                              f"the sample rate {1 / sample_time:g} Hz or divide it")
        n_sub = k * math.ceil(n_sub / k)
        return n_sub, n_sub // k


@dataclass(frozen=True)
class Sensor:
    """Measurement: full state, plus optional encoder quantisation and seeded noise.

    ``quantization``: encoder resolution (rad) of (theta_M, theta_J); 0 = ideal.
    ``noise_std``: standard deviation added to every state (scalar or per state).
    """

    quantization: tuple[float, float] = (0.0, 0.0)
    noise_std: float | tuple[float, ...] = 0.0
    seed: int = 0

    def quant_array(self) -> np.ndarray:
        q = np.asarray(self.quantization, float).ravel()
        if q.size == 1:
            q = np.repeat(q, 2)
        if q.size != 2 or np.any(q < 0) or not np.all(np.isfinite(q)):
            raise ConfigError("simulation.quantization must be one or two values >= 0 (rad)")
        return q

    def noise_array(self, n_samples: int, n_states: int) -> np.ndarray:
        std = np.asarray(self.noise_std, float).ravel()
        if np.any(std < 0) or not np.all(np.isfinite(std)):
            raise ConfigError("simulation.noise_std must be >= 0")
        if not np.any(std > 0):
            return np.zeros((0, n_states))
        if std.size not in (1, n_states):
            raise ConfigError(f"simulation.noise_std needs 1 or {n_states} values")
        rng = np.random.default_rng(self.seed)
        return rng.standard_normal((n_samples, n_states)) * std


@dataclass
class SimulationResult:
    """Outcome of :func:`simulate` (in the style of ``scipy.integrate.solve_ivp``).

    Attributes
    ----------
    t : ndarray (m,)
        Record times, s.
    y : ndarray (m, 2n+4)
        States at the record times (layout of :class:`flexarm.model.StateLayout`).
    tau : ndarray (m,)
        Motor torque held at each record time, N m.
    ref : ndarray (m, 3)
        Reference angle, rate, acceleration.
    status : int
        0 success, -1 diverged.
    message : str
    """

    t: np.ndarray
    y: np.ndarray
    tau: np.ndarray
    ref: np.ndarray
    status: int
    message: str
    model: ArmModel
    plant: str
    sample_time: float
    substeps: int
    disturbance: Disturbance
    has_reference: bool = True
    info: dict = field(default_factory=dict)

    @property
    def success(self) -> bool:
        return self.status == STATUS_OK

    @property
    def theta_J(self):
        return self.y[:, 1]

    @property
    def theta_M(self):
        return self.y[:, 0]

    @property
    def error(self):
        """Tracking error e = theta_J - theta*, rad."""
        return self.y[:, 1] - self.ref[:, 0]

    @property
    def u_tip(self):
        return self.model.tip_deflection(self.y)

    @property
    def root_strain(self):
        return self.model.root_strain(self.y)

    def columns(self) -> dict[str, np.ndarray]:
        """The time series as named columns (the layout of ``timeseries.csv``)."""
        lay = self.model.layout
        cols = {"t": self.t, "theta_M": self.y[:, 0], "theta_J": self.y[:, 1],
                "dtheta_M": self.y[:, lay.dtheta_M], "dtheta_J": self.y[:, lay.dtheta_J]}
        for i in range(lay.n_modes):
            cols[f"q_{i + 1}"] = self.y[:, 2 + i]
        cols["u_tip"] = self.u_tip
        cols["root_strain"] = self.root_strain
        cols["tau_M"] = self.tau
        for i in range(lay.n_modes):
            cols[f"dq_{i + 1}"] = self.y[:, lay.n_dof + 2 + i]
        if self.has_reference:
            cols["theta_ref"] = self.ref[:, 0]
            cols["error"] = self.error
        return cols


def _check_duration(duration, sample_time):
    if not (isinstance(duration, int | float) and math.isfinite(duration) and duration > 0):
        raise ConfigError(f"simulation.duration = {duration} is out of range: must be > 0 (s)")
    n = round(duration / sample_time)
    if n < 1:
        raise ConfigError(f"simulation.duration = {duration} is shorter than one sample "
                          f"({sample_time} s)")
    return n


def simulate(plant: _Plant, controller: Controller, duration: float,
             disturbance: Disturbance | None = None, x0=None, integrator: RK4 | None = None,
             recorder: Recorder | None = None, sensor: Sensor | None = None,
             raise_on_divergence: bool = False,
             force_python: bool = False) -> SimulationResult:
    """Simulate the sampled-data closed loop for ``duration`` seconds.

    Parameters
    ----------
    plant : FlexiblePlant or RigidPlant
    controller : Controller
        A built-in law (compiled loop) or any object with ``sample_time``, ``reset()`` and
        ``step(t, y)`` (Python loop).  It is reset first.
    duration : float
        Simulated time, s (rounded to whole samples).
    disturbance : Disturbance, optional
    x0 : array, optional
        Initial state (default: rest at theta = 0).
    integrator, recorder, sensor : optional
        Defaults ``RK4()``, ``Recorder(1000)``, ``Sensor()``.
    The run counts as diverged (status -1) when a state is non-finite or leaves the
    physically meaningful range of :func:`divergence_bounds`.
    raise_on_divergence : bool
        Raise :class:`SimulationDiverged` instead of returning ``status = -1``.
    force_python : bool
        Run built-in controllers in the Python loop (for testing the compiled one).
    """
    disturbance = Disturbance() if disturbance is None else disturbance
    integrator = RK4() if integrator is None else integrator
    recorder = Recorder() if recorder is None else recorder
    sensor = Sensor() if sensor is None else sensor
    model = plant.model
    Ts = float(controller.sample_time)
    n_samples = _check_duration(duration, Ts)
    n_sub, rec_sub = recorder.layout(Ts, integrator.substeps(plant, Ts))
    ns = plant.state_size
    x = model.rest_state() if x0 is None else np.array(x0, dtype=float)
    if x.shape != (ns,):
        raise ConfigError(f"simulation initial state has {x.size} values, expected {ns}")
    if plant.rigid:  # the rigid model keeps theta_M = N theta_J and q = 0
        x[model.layout.q] = 0.0
        x[model.layout.dq] = 0.0
        x[0] = model.params.gear_ratio * x[1]
        x[model.layout.dtheta_M] = model.params.gear_ratio * x[model.layout.dtheta_J]
    total_sub = n_samples * n_sub
    n_rec = total_sub // rec_sub + 1
    out_t = np.empty(n_rec)
    out_x = np.empty((n_rec, ns))
    out_tau = np.empty(n_rec)
    out_ref = np.empty((n_rec, 3))
    arrays = plant.arrays()
    dp = disturbance.kernel()
    entry = disturbance.entry_code
    noise = sensor.noise_array(n_samples, ns)
    quant = sensor.quant_array()
    x_last = np.empty(ns)
    bounds = divergence_bounds(model)
    controller.reset()
    reference = getattr(controller, "reference", None)
    has_ref = reference is not None and type(reference).__name__ != "NoReference"
    if isinstance(controller, _Compiled):
        if controller.model.n_modes != model.n_modes:
            raise ConfigError(f"the controller's model has {controller.model.n_modes} modes but "
                              f"the plant has {model.n_modes}; use the same model.n_modes")
        rp, rtab = controller.reference.kernel()
    else:
        rp, rtab = np.array([0.0, 0, 0, 0, 0]), np.zeros((2, 4))
    if isinstance(controller, _Compiled) and not force_python:
        cp, cs, kf, aq, ctab, grid = controller.kernel()
        status, nrec, k_bad = closed_loop(
            x, 0.0, Ts, n_samples, n_sub, rec_sub, *arrays, dp, entry, cp, cs, kf, aq, ctab,
            grid, ck.RULES, ck.OUT_CENTRES, ck.OUT_HALF_WIDTH, rp, rtab, noise, quant,
            bounds, out_t, out_x, out_tau, out_ref, x_last)
    else:
        status, nrec, k_bad = _python_loop(
            controller, x, Ts, n_samples, n_sub, rec_sub, arrays, dp, entry, rp, rtab, noise,
            quant, bounds, out_t, out_x, out_tau, out_ref, x_last)
    if status == STATUS_OK:
        message = (f"simulated {n_samples * Ts:g} s: {n_samples} samples of {Ts:g} s, "
                   f"{n_sub} RK4 substeps each")
    else:
        tb = (k_bad + 1) * Ts
        last = x_last
        ratio = np.where(np.isfinite(last), np.abs(last) / bounds[:ns], np.inf)
        delta = last[0] / model.params.gear_ratio - last[1]
        if np.isfinite(delta) and abs(delta) / bounds[ns] > ratio.max():
            name, value, lim = "gear deflection delta", delta, bounds[ns]
        else:
            worst = int(np.argmax(ratio))
            name, value, lim = model.layout.names()[worst], last[worst], bounds[worst]
        message = (f"simulation diverged at t = {tb:.4g} s: {name} = {value:.3g} "
                   f"(limit {lim:.3g}); the closed loop is unstable")
        if raise_on_divergence:
            raise SimulationDiverged(message, tb, last)
    return SimulationResult(out_t[:nrec].copy(), out_x[:nrec].copy(), out_tau[:nrec].copy(),
                            out_ref[:nrec].copy(), int(status), message, model, plant.name, Ts,
                            n_sub, disturbance, has_ref, {"x_final": x_last})


def divergence_bounds(model: ArmModel) -> np.ndarray:
    """Limits beyond which a state is physically meaningless (a run then 'diverged').

    Angles 1e4 rad, rates 1e5 rad/s (motor 1e7), modal coordinates a tip deflection of
    2 L, their rates 1e4 times that, and the gear deflection 1 rad (the last entry).
    """
    lay = model.layout
    n = lay.n_modes
    tipc = np.maximum(np.abs(model.modes.tip), 1e-12)
    qmax = 2.0 * model.params.length / tipc
    return np.concatenate([[1e6, 1e4], qmax, [1e7, 1e5], 1e4 * qmax[:n], [1.0]])


def _python_loop(controller, x0, Ts, n_samples, n_sub, rec_sub, arrays, dp, entry, rp, rtab,
                 noise, quant, bounds, out_t, out_x, out_tau, out_ref, x_last):
    """The same loop as _loop_kernel.closed_loop, with a Python controller."""
    x = x0.copy()
    work = np.empty((5, x.size))
    hstep = Ts / n_sub
    nrec = 0
    sub_count = 0
    buf = np.empty(3)
    for k in range(n_samples):
        t = k * Ts
        y = x.copy()
        if noise.shape[0]:
            y += noise[k]
        for i in range(2):
            if quant[i] > 0:
                y[i] = np.round(y[i] / quant[i]) * quant[i]
        tau = float(controller.step(t, y))
        done = 0
        while done < n_sub:
            if sub_count % rec_sub == 0 and nrec < out_t.size:
                tr = t + done * hstep
                out_t[nrec] = tr
                out_x[nrec] = x
                out_tau[nrec] = tau
                reference_value(tr, rp, rtab, buf)
                out_ref[nrec] = buf
                nrec += 1
            steps = min(rec_sub - sub_count % rec_sub, n_sub - done)
            pk.rk4_steps(t + done * hstep, x, tau, hstep, steps, *arrays, dp, entry, work)
            done += steps
            sub_count += steps
        if not (np.all(np.isfinite(x)) and np.all(np.abs(x) <= bounds[:-1])
                and abs(x[0] / arrays[0][pk.SP_N] - x[1]) <= bounds[-1]):
            x_last[:] = x
            return -1, nrec, k
    if sub_count % rec_sub == 0 and nrec < out_t.size:
        out_t[nrec] = n_samples * Ts
        out_x[nrec] = x
        out_tau[nrec] = out_tau[nrec - 1] if nrec else 0.0
        reference_value(n_samples * Ts, rp, rtab, buf)
        out_ref[nrec] = buf
        nrec += 1
    x_last[:] = x
    return 0, nrec, n_samples
