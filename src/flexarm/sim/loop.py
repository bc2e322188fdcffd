"""Sampled-data closed-loop simulation: plant, controller, integrator and recorder.

The controller runs every ``sample_time`` on the measured state and its torque is held
(zero-order hold) while the plant is integrated between samples (:class:`ETD4` or
:class:`RK4`, :func:`flexarm.sim.integrator.default_integrator`).  Built-in
controllers run in the compiled loop (:mod:`flexarm.sim.kernel`), any other controller
object in a Python loop with the same compiled integrator.
"""

from __future__ import annotations

import math
import os
import sys
import time

import numpy as np

from ..arm import ArmModel
from ..arm import kernel as pk
from ..arm.capture import PayloadChange, after_change, impact
from ..arm.sensors import Sensor, SensorSet
from ..control import kernel as ck
from ..control.laws import Controller, _Compiled
from ..errors import ConfigError, SimulationDiverged
from .disturbance import Disturbance
from .integrator import ETD4, RK4, default_integrator
from .kernel import STATUS_OK, closed_loop
from .plant import _Plant
from .recorder import Recorder
from .result import SimulationResult

__all__ = ["simulate", "divergence_bounds"]


def _check_duration(duration, sample_time):
    if not (isinstance(duration, int | float) and math.isfinite(duration) and duration > 0):
        raise ConfigError(f"simulation.duration = {duration} is out of range: must be > 0 (s)")
    n = round(duration / sample_time)
    if n < 1:
        raise ConfigError(f"simulation.duration = {duration} is shorter than one sample "
                          f"({sample_time} s)")
    return n


#: the most integrator substeps per controller sample a run may need (docs/model.md)
MAX_SUBSTEPS = 2000
#: simulated seconds per call of the compiled loop: the noise is drawn and progress
#: shown per chunk; a call costs some 0.1 ms of dispatch, a chunk 0.1-1 s of compute
CHUNK_SECONDS = 1.0
#: wall seconds after which a run on a terminal shows a progress bar
PROGRESS_AFTER = 5.0
#: the share of the machine's free memory a run's record may take
MEMORY_SHARE = 0.8


class _NoBar:
    def update(self, n):
        pass

    def close(self):
        pass


class _Progress:
    """tqdm on stderr once the run has taken PROGRESS_AFTER wall seconds and is not
    nearly done; nothing when stderr is not a terminal."""

    def __init__(self, total):
        self.total = total
        self.done = 0.0
        self.tic = time.perf_counter()
        self.bar = None

    def update(self, n):
        self.done += n
        if self.bar is None:
            elapsed = time.perf_counter() - self.tic
            if elapsed >= PROGRESS_AFTER and self.done < 0.9 * self.total:
                from tqdm import tqdm
                self.bar = tqdm(total=round(self.total, 6), initial=round(self.done, 6),
                                unit="s", desc="simulating", file=sys.stderr, leave=False,
                                bar_format="{desc}: {percentage:3.0f}% |{bar}| "
                                "{n:.0f}/{total:.0f} s [{elapsed}<{remaining}]")
        else:
            self.bar.update(n)

    def close(self):
        if self.bar is not None:
            self.bar.close()


def _progress(total, progress):
    """The run's progress display: ``progress`` None = on a terminal only."""
    if progress is None:
        progress = sys.stderr.isatty()
    return _Progress(total) if progress else _NoBar()


def simulate(plant: _Plant, controller: Controller, duration: float,
             disturbance: Disturbance | None = None, x0=None,
             integrator: RK4 | ETD4 | None = None,
             recorder: Recorder | None = None, sensor: Sensor | SensorSet | None = None,
             raise_on_divergence: bool = False,
             force_python: bool = False, progress: bool | None = False,
             events=()) -> SimulationResult:
    """Simulate the sampled-data closed loop for ``duration`` seconds.

    Parameters
    ----------
    plant : FlexiblePlant or RigidPlant
    controller : Controller
        A built-in law or :class:`flexarm.control.lti.LinearController` (compiled loop),
        or any object with ``sample_time``, ``reset()`` and ``step(t, z)`` (Python loop).
        It is reset first.
    duration : float
        Simulated time, s (rounded to whole samples).
    disturbance : Disturbance, optional
    x0 : array, optional
        Initial state (default: rest at theta = 0).
    integrator, recorder : optional
        Defaults: ``ETD4()`` for the flexible ``"elastica"`` and ``"linear"`` plants,
        ``RK4()`` otherwise (:func:`flexarm.sim.integrator.default_integrator`);
        ``Recorder(1000)``.
    sensor : Sensor or SensorSet, optional
        What the controller measures: the ideal full state (``Sensor``, the default for
        the built-in laws, which read the state) or the rig's channels (``SensorSet``).
        A controller designed for a measurement (``controller.measurement``) is measured
        with it by default, and refuses another.
    raise_on_divergence : bool
        Raise :class:`SimulationDiverged` instead of returning ``status = -1``.  The run
        counts as diverged (status -1) when a state is non-finite or leaves the
        physically meaningful range of :func:`divergence_bounds`.
    force_python : bool
        Run built-in controllers in the Python loop (for testing the compiled one).
    progress : bool or None
        A progress bar on stderr for a run that takes more than a few seconds: False
        (default) never, True always, None when stderr is a terminal (``flexarm
        simulate``).
    events : sequence of PayloadChange
        Payloads caught or released at the tip during the run
        (:mod:`flexarm.arm.capture`: the contact law, the model after).  Each acts at the
        recorded sample instant nearest its time; the controller is not told.  The
        result's ``info["events"]`` records each (its time, kind, the energy and the
        angular momentum before and after).
    """
    disturbance = Disturbance() if disturbance is None else disturbance
    integrator = default_integrator(plant) if integrator is None else integrator
    integrator.check(plant)
    recorder = Recorder() if recorder is None else recorder
    model = plant.model
    sensor = _measurement(controller, sensor, model)
    Ts = float(controller.sample_time)
    n_samples = _check_duration(duration, Ts)
    events = sorted(events, key=lambda e: e.time)
    for e in events:
        if not isinstance(e, PayloadChange):
            raise ConfigError(f"events: {e!r} is not a PayloadChange")
        if not 0.0 < e.time < n_samples * Ts:
            raise ConfigError(f"events.time = {e.time:g} s is out of range: an event must "
                              f"lie inside the run, 0 < time < {n_samples * Ts:g} s")
    if events and plant.rigid:
        raise ConfigError("events: a payload changed during a run needs the flexible plant "
                          "(simulation.plant = 'flexible')")
    # the plants of the run, one per payload; the step is the stiffest one's
    plants = [plant]
    for e in events:
        m = after_change(plants[-1].model, e.tip_mass, e.tip_inertia)
        plants.append(type(plant)(m, plant.drive))
    n_sub_needed = max(integrator.substeps(pl, Ts) for pl in plants)
    if n_sub_needed > MAX_SUBSTEPS:
        raise ConfigError(
            f"model.n_modes = {model.n_modes}: the plant's fastest mode needs "
            f"{n_sub_needed} {integrator.name} substeps per {Ts:g} s sample, more than "
            f"{MAX_SUBSTEPS}: use fewer modes (docs/model.md, \"Plausible arms\")")
    n_sub, rec_sub = recorder.layout(Ts, n_sub_needed)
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
    nz = ns if sensor.ideal else sensor.size
    out_t = np.empty(n_rec)
    out_x = np.empty((n_rec, ns))
    out_tau = np.empty(n_rec)
    out_ref = np.empty((n_rec, 3))
    # the measurements per sample, or per recorded sample when the record is sparser:
    # the record rate asked for bounds the memory, not the duration
    z_every = samples_per_record(n_sub, rec_sub)
    out_z = np.empty((-(-n_samples // z_every), nz))
    _check_memory(n_rec, ns, out_z.shape[0], nz, duration, recorder.rate)
    arrays = plant.arrays()
    etd = integrator.matrices(plant, Ts / n_sub)
    dp = disturbance.kernel()
    entry = disturbance.entry_code
    noise_stream = (sensor.noise_stream(Ts, ns) if sensor.ideal else
                    sensor.noise_stream(Ts))
    quant = sensor.quant_array() if sensor.ideal else np.zeros(2)
    channels = sensor.kernel(model, Ts)
    x_last = np.empty(ns)
    bounds = divergence_bounds(model)
    controller.reset()
    reference = getattr(controller, "reference", None)
    has_ref = reference is not None and type(reference).__name__ != "NoReference"
    if isinstance(controller, _Compiled):
        if sensor.ideal and controller.model.n_modes != model.n_modes:
            # the measured state is the plant's: a law on it needs the same layout (a
            # controller behind the rig's sensors may use any model)
            raise ConfigError(f"the controller's model has {controller.model.n_modes} modes but "
                              f"the plant has {model.n_modes}; use the same model.n_modes "
                              "(or the rig's sensors and an estimator)")
        rp, rtab = controller.reference.kernel()
    elif has_ref and callable(getattr(reference, "kernel", None)):
        # a Python controller with one of flexarm's references: record it as the
        # compiled loop does (the metrics measure the run against it)
        rp, rtab = reference.kernel()
    else:
        rp, rtab = np.array([0.0, 0, 0, 0, 0]), np.zeros((2, 4))
    if callable(getattr(controller, "check_horizon", None)):
        controller.check_horizon(n_samples)
    # each event at a recorded sample (a chunk of the loop starts on one), inside the run
    k_events = [min(max(z_every * round(e.time / (Ts * z_every)), z_every),
                    z_every * ((n_samples - 1) // z_every)) for e in events]
    event_log = []

    def apply_event(i, k, x, arrays, held, dx_carry):
        """The payload change of event i at sample k: the state after, the new plant's
        arrays (the drive's memory carried over) and dx/dt for the accelerometer."""
        x_after, info = impact(plants[i].model, plants[i + 1].model, x)
        new = plants[i + 1].arrays()
        new[0][pk.SP_MEM:pk.SP_SIZE] = arrays[0][pk.SP_MEM:pk.SP_SIZE]
        if dx_carry is not None:
            pk.rhs(k * Ts, x_after, float(held), *new, dp, entry, dx_carry)
        event_log.append({"time": k * Ts, **info})
        return x_after, new

    if isinstance(controller, _Compiled) and not force_python:
        cp, cs, kf, aq, ctab, grid = controller.kernel()
        blocks = controller.blocks()
        # in chunks of about CHUNK_SECONDS of simulated time, a whole number of records
        # each: the noise is drawn per chunk, and progress can be shown between them
        chunk = max(z_every, z_every * round(CHUNK_SECONDS / Ts / z_every))
        carry, dx_carry = np.zeros(2 + nz), np.zeros(ns)
        k0, nrec, status, k_bad = 0, 0, STATUS_OK, n_samples
        next_event = 0
        bar = _progress(n_samples * Ts, progress)
        while k0 < n_samples:
            if next_event < len(events) and k0 == k_events[next_event]:
                x, arrays = apply_event(next_event, k0, x, arrays, carry[0], dx_carry)
                next_event += 1
            n = min(chunk, n_samples - k0)
            if next_event < len(events):
                n = min(n, k_events[next_event] - k0)
            last = k0 + n == n_samples
            status, nr, kb = closed_loop(
                x, 0.0, Ts, n, n_sub, rec_sub, *arrays, dp, entry, integrator.method, etd,
                cp, cs, kf, aq, ctab, grid, ck.RULES, ck.OUT_CENTRES, ck.OUT_HALF_WIDTH, rp,
                rtab, noise_stream.next(n), quant, *channels, *blocks, sensor.delay, bounds,
                out_t[nrec:], out_x[nrec:], out_tau[nrec:], out_ref[nrec:],
                out_z[k0 // z_every:], x_last, k0, last, carry, dx_carry, z_every)
            nrec += nr
            if status != STATUS_OK:
                k_bad = k0 + kb
                break
            x = x_last.copy()
            k0 += n
            bar.update(n * Ts)
        bar.close()
    else:
        noise = noise_stream.next(n_samples)
        loop_state = dict(_LOOP_START)
        bounds_k = [0, *k_events, n_samples]
        for i in range(len(bounds_k) - 1):
            if i > 0:
                x, arrays = apply_event(i - 1, bounds_k[i], x, arrays, loop_state["held"],
                                        None)
            status, nrec, k_bad = _python_loop(
                controller, plant, sensor, x, Ts, n_samples, n_sub, rec_sub, arrays, dp,
                entry, rp, rtab, noise, quant, bounds, out_t, out_x, out_tau, out_ref, out_z,
                x_last, integrator.method, etd, bounds_k[i], bounds_k[i + 1], loop_state)
            if status != STATUS_OK:
                break
            x = x_last.copy()
    info = {"x_final": x_last}
    if events:
        info["events"] = event_log
    if getattr(controller, "identifies_payload", False):
        # the controller's online payload estimate at each record: its latest sample's
        est, std = controller.payload_history(n_samples)
        k = np.minimum((out_t[:nrec] / Ts + 1e-9).astype(int), n_samples - 1)
        info["payload"] = {"estimate_kg": est[k], "std_kg": std[k],
                           "final_kg": controller.payload_estimate,
                           "final_std_kg": controller.payload_std,
                           "out_of_range": controller.payload_out_of_range}
        adaptation = getattr(controller, "payload_adaptation", None)
        if adaptation is not None:
            info["payload"]["adaptation"] = adaptation
    if status == STATUS_OK:
        message = (f"simulated {n_samples * Ts:g} s: {n_samples} samples of {Ts:g} s, "
                   f"{n_sub} {integrator.name} substeps each")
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
    n_meas = min(n_samples, k_bad + 1) if status != STATUS_OK else n_samples
    n_meas = -(-n_meas // z_every)
    info["z_every"] = z_every
    ctrl_status = getattr(controller, "status", None)
    if isinstance(ctrl_status, dict):
        info["controller_status"] = ctrl_status
        if ctrl_status["state"] != "ok":
            message += (f"; controller {ctrl_status['state']} at t = "
                        f"{ctrl_status['time']:.4g} s ({ctrl_status['reason']}; "
                        f"{ctrl_status['rejected_samples']} samples rejected)")
    # views, not copies: a long run's record is most of its memory
    return SimulationResult(out_t[:nrec], out_x[:nrec], out_tau[:nrec], out_ref[:nrec],
                            int(status), message, model, plant.name, Ts, n_sub, disturbance,
                            has_ref, info, z=out_z[:n_meas],
                            z_labels=list(sensor.labels(model)))


def samples_per_record(n_sub: int, rec_sub: int) -> int:
    """Samples between records (1 when there is one record or more per sample)."""
    return max(rec_sub // n_sub, 1) if rec_sub >= n_sub else 1


def record_bytes(n_rec: int, ns: int, n_samples: int, nz: int) -> int:
    """Bytes a run's record takes: t, the state, the torque and the reference per record,
    the measurement per sample (float64)."""
    return 8 * (n_rec * (ns + 5) + n_samples * nz)


def _available_bytes() -> int | None:
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def _check_memory(n_rec, ns, n_samples, nz, duration, rate):
    """Refuse, before the run, a record that would not fit in memory (MEMORY_SHARE of
    what the machine has free), naming the settings that size it."""
    need = record_bytes(n_rec, ns, n_samples, nz)
    free = _available_bytes()
    if free is not None and need > MEMORY_SHARE * free:
        raise ConfigError(
            f"simulation.duration = {duration:g} s at simulation.record_rate = {rate:g} Hz "
            f"needs {need / 1e9:.3g} GB of record (and {n_samples * nz * 8 / 1e9:.3g} GB of "
            f"it the measurements, one row per sample), more than {MEMORY_SHARE:.0%} of the "
            f"{free / 1e9:.3g} GB free: lower the record rate or the duration")


def _measurement(controller, sensor, model):
    """The measurement of this run: the given one, else the controller's own, else the
    ideal full state; refused where the controller cannot read it."""
    own = getattr(controller, "measurement", None)
    if sensor is None:
        sensor = own if own is not None else Sensor()
    elif own is not None and (own.ideal != sensor.ideal or own.delay != sensor.delay or
                              list(own.labels(model)) != list(sensor.labels(model))):
        raise ConfigError(f"the controller reads {own.labels(model)} with a delay of "
                          f"{own.delay} sample(s) but the sensors give "
                          f"{sensor.labels(model)} with {sensor.delay}; design it for "
                          "these sensors")
    if not sensor.ideal and isinstance(controller, _Compiled) and own is None \
            and controller.reads_state:
        raise ConfigError("this controller reads the full state (modal coordinates "
                          "included), which the rig's sensors do not give: use "
                          "sensors.ideal = true, or a controller with a state estimator")
    return sensor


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


#: the Python loop's state at the run's start (:func:`_python_loop`)
_LOOP_START = {"held": 0.0, "pending": 0.0, "z_prev": 0.0, "sub_count": 0, "nrec": 0}


def _python_loop(controller, plant, sensor, x0, Ts, n_samples, n_sub, rec_sub, arrays, dp,
                 entry, rp, rtab, noise, quant, bounds, out_t, out_x, out_tau, out_ref, out_z,
                 x_last, method, etd, k_begin, k_end, state):
    """The same loop as flexarm.sim.kernel.closed_loop, with a Python controller: samples
    ``k_begin`` to ``k_end`` of a run of ``n_samples``; ``state`` (held and pending
    torques, the last measurement, the substep and record counts: :data:`_LOOP_START`)
    carries the loop from one segment to the next (a payload change between them)."""
    channels = None if sensor.ideal else sensor.kernel(plant.model, Ts)
    x = x0.copy()
    work = np.empty((pk.WORK_ROWS, x.size))
    nw = np.empty((4, x.size // 2))
    hstep = Ts / n_sub
    nrec = state["nrec"]
    sub_count = state["sub_count"]
    buf = np.empty(3)
    held = state["held"]
    pending = state["pending"]
    z_every = samples_per_record(n_sub, rec_sub)
    z_prev = state["z_prev"]
    for k in range(k_begin, k_end):
        t = k * Ts
        if sensor.ideal:
            z = x.copy()
            if noise.shape[0]:
                z += noise[k]
            for i in range(2):
                if quant[i] > 0:
                    z[i] = np.round(z[i] / quant[i]) * quant[i]
        else:
            z_new = _rig_measurement(channels, sensor.needs_acceleration, arrays, t, x, held,
                                     dp, entry, noise[k] if noise.shape[0] else None)
            stuck = (channels[1][2] >= 0) & (k >= channels[1][2])
            z = np.where(stuck, z_prev, z_new)
            z_prev = z
        if k % z_every == 0:
            out_z[k // z_every] = z
        tau_c = float(controller.step(t, z))
        if sensor.delay:
            tau, pending = pending, tau_c
        else:
            tau = tau_c
        held = tau
        done = 0
        while done < n_sub:
            if sub_count % rec_sub == 0 and nrec < out_t.size:
                tr = t + done * hstep
                out_t[nrec] = tr
                out_x[nrec] = x
                out_tau[nrec] = tau
                ck.reference_value(tr, rp, rtab, buf)
                out_ref[nrec] = buf
                nrec += 1
            steps = min(rec_sub - sub_count % rec_sub, n_sub - done)
            # ETD4's linear part is frozen once per sample, not at each record instant
            mth = pk.METHOD_ETD4_KEEP if (method == pk.METHOD_ETD4 and done) else method
            pk.steps(t + done * hstep, x, tau, hstep, steps, False, mth, *arrays, dp, entry,
                     etd, work, nw)
            done += steps
            sub_count += steps
        if not (np.all(np.isfinite(x)) and np.all(np.abs(x) <= bounds[:-1])
                and abs(x[0] / arrays[0][pk.SP_N] - x[1]) <= bounds[-1]):
            x_last[:] = x
            return -1, nrec, k
    state.update(held=held, pending=pending, z_prev=z_prev, sub_count=sub_count, nrec=nrec)
    if k_end < n_samples:
        x_last[:] = x
        return 0, nrec, k_end
    if sub_count % rec_sub == 0 and nrec < out_t.size:
        out_t[nrec] = n_samples * Ts
        out_x[nrec] = x
        out_tau[nrec] = out_tau[nrec - 1] if nrec else 0.0
        ck.reference_value(n_samples * Ts, rp, rtab, buf)
        out_ref[nrec] = buf
        nrec += 1
    x_last[:] = x
    return 0, nrec, n_samples


def _rig_measurement(channels, needs_acc, arrays, t, x, held, dp, entry, noise):
    """The rig's channels at t, as the compiled loop measures them: the accelerometer
    from the compiled dx/dt under the held torque and the disturbance at t.
    ``channels`` is ``sensor.kernel(model)`` and ``arrays`` the plant's, built once."""
    codes, chan, lin, ta = channels
    z = lin @ x
    if needs_acc:
        dx = np.empty(x.size)
        pk.rhs(float(t), x, float(held), *arrays, dp, entry, dx)
        z[codes == pk.CH_ACCELEROMETER] = pk.tip_normal_acceleration(x, dx, ta)
    if noise is not None:
        z = z + noise
    z = np.clip(z, -chan[1], chan[1])
    steps = chan[0]
    q = steps > 0
    z[q] = np.round(z[q] / steps[q]) * steps[q]
    return z
