"""Sampled-data closed-loop simulation: plant, controller, integrator and recorder.

The controller runs every ``sample_time`` on the measured state and its torque is held
(zero-order hold) while the plant is integrated between samples (:class:`ETD4` or
:class:`RK4`, :func:`flexarm.sim.integrator.default_integrator`).  Built-in
controllers run in the compiled loop (:mod:`flexarm.sim.kernel`), any other controller
object in a Python loop with the same compiled integrator.
"""

from __future__ import annotations

import math

import numpy as np

from ..arm import ArmModel
from ..arm import kernel as pk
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


def simulate(plant: _Plant, controller: Controller, duration: float,
             disturbance: Disturbance | None = None, x0=None,
             integrator: RK4 | ETD4 | None = None,
             recorder: Recorder | None = None, sensor: Sensor | SensorSet | None = None,
             raise_on_divergence: bool = False,
             force_python: bool = False) -> SimulationResult:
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
    """
    disturbance = Disturbance() if disturbance is None else disturbance
    integrator = default_integrator(plant) if integrator is None else integrator
    integrator.check(plant)
    recorder = Recorder() if recorder is None else recorder
    model = plant.model
    sensor = _measurement(controller, sensor, model)
    Ts = float(controller.sample_time)
    n_samples = _check_duration(duration, Ts)
    n_sub_needed = integrator.substeps(plant, Ts)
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
    out_z = np.empty((n_samples, nz))
    arrays = plant.arrays()
    etd = integrator.matrices(plant, Ts / n_sub)
    dp = disturbance.kernel()
    entry = disturbance.entry_code
    noise = sensor.noise_array(n_samples, ns, sample_time=Ts)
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
    if isinstance(controller, _Compiled) and not force_python:
        cp, cs, kf, aq, ctab, grid = controller.kernel()
        status, nrec, k_bad = closed_loop(
            x, 0.0, Ts, n_samples, n_sub, rec_sub, *arrays, dp, entry, integrator.method, etd,
            cp, cs, kf, aq, ctab, grid, ck.RULES, ck.OUT_CENTRES, ck.OUT_HALF_WIDTH, rp, rtab,
            noise, quant, *channels, *controller.blocks(), sensor.delay, bounds, out_t, out_x,
            out_tau, out_ref, out_z, x_last)
    else:
        status, nrec, k_bad = _python_loop(
            controller, plant, sensor, x, Ts, n_samples, n_sub, rec_sub, arrays, dp, entry,
            rp, rtab, noise, quant, bounds, out_t, out_x, out_tau, out_ref, out_z, x_last,
            integrator.method, etd)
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
    info = {"x_final": x_last}
    ctrl_status = getattr(controller, "status", None)
    if isinstance(ctrl_status, dict):
        info["controller_status"] = ctrl_status
        if ctrl_status["state"] != "ok":
            message += (f"; controller {ctrl_status['state']} at t = "
                        f"{ctrl_status['time']:.4g} s ({ctrl_status['reason']}; "
                        f"{ctrl_status['rejected_samples']} samples rejected)")
    return SimulationResult(out_t[:nrec].copy(), out_x[:nrec].copy(), out_tau[:nrec].copy(),
                            out_ref[:nrec].copy(), int(status), message, model, plant.name, Ts,
                            n_sub, disturbance, has_ref, info,
                            z=out_z[:n_meas].copy(), z_labels=list(sensor.labels(model)))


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


def _python_loop(controller, plant, sensor, x0, Ts, n_samples, n_sub, rec_sub, arrays, dp,
                 entry, rp, rtab, noise, quant, bounds, out_t, out_x, out_tau, out_ref, out_z,
                 x_last, method, etd):
    """The same loop as flexarm.sim.kernel.closed_loop, with a Python controller."""
    channels = None if sensor.ideal else sensor.kernel(plant.model, Ts)
    x = x0.copy()
    work = np.empty((pk.WORK_ROWS, x.size))
    nw = np.empty((4, x.size // 2))
    hstep = Ts / n_sub
    nrec = 0
    sub_count = 0
    buf = np.empty(3)
    held = 0.0
    pending = 0.0
    for k in range(n_samples):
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
            z = np.where(stuck, out_z[k - 1] if k else 0.0, z_new)
        out_z[k] = z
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
