r"""The rig controller: model-based feedforward, a Kalman filter and an LQR, each setting
from a stated rule (``docs/rig.md`` gives every rule and the reasoning behind it).

:func:`design_rig` returns a :class:`flexarm.control.lqg.RigController` (a
:class:`~flexarm.control.lti.LinearController`: the whole controller is data for the
compiled block) and an ``info`` dict of every derived setting:

Feedforward (:mod:`flexarm.control.feedforward`)
    * a **sine** task: the beam's periodic orbit under the sine, and a hub path from rest
      that joins the sine after one period (``start_from_rest``) with the controller's
      beam landing on its orbit; the exact inverse dynamics of that path
      (``inverse_dynamics``), 1 ms hold averages;
    * a **rest-to-rest** task: the move planned on the k = 5 Chebyshev payloads of
      0.15-0.25 kg (``rest_to_rest``; every design payload's beam ends at rest), then its
      inverse dynamics on the controller's model;
    * the torque limit keeps M_s E/N for the feedback (``margin``): a reference the limit
      cannot follow is refused with a one-line error naming it.

Estimator (:mod:`flexarm.control.estimation`)
    * R: the sensors' own error variances;
    * the disturbance: a torque at the motor, an integrated random walk of order m = 2
      (the lowest order that follows a ramp without lag), its driving noise by the
      "discrete white noise acceleration" rule: rms per sample = the bound of
      d^(m) of the specified disturbance, sigma_w = (M_s E/N) omega_E^m, S_w = sigma_w^2 Ts;
    * the link's model error, a white tip force of intensity S_F, the smallest for which
      (``link_noise = "robust"``, the default) the loop on the controller's model with the
      payload at either end of ``payload_range`` and modal damping ``robust_damping``
      decays at least as fast as that plant's own slowest flexible mode (the rigid-body
      pair left out by frequency: :func:`own_decay`); ``"robust_undamped"``: the same
      end plants undamped, and the loop must give them the decay
      robust_damping x omega_1 by feedback alone (stable on TABLE I's undamped beam at
      every payload of the range, at a cost in the n = 4 and gear-stiffness cases:
      ``docs/rig.md``, "Off-nominal payload"); ``"separation"``: the estimator's
      least-damped pole below sqrt(omega_1 omega_2) damped at least as well as the
      regulator's.  A rule
      no intensity meets is refused with an error;
    * measurement filters: every channel low-passed (first order) at
      omega_f = sqrt(omega_1 omega_2), the upper edge of the regulator's band, modelled
      with white noise of the raw variance after it.

Regulator (:mod:`flexarm.control.lqg`): energy weights, a virtual hub spring at
omega_1, the integral of the measured hub error, resonators at the reference's
harmonics below omega_1 / sigma, the torque weight maximising the least damping of the
hub / first-mode group; the torque limit 1.91 N m with back-calculation for the
integral and resonators.

The comparison (``feedback = "composite"``): the fuzzy SMC + fast discrete LQR of
:func:`flexarm.control.design.design_flexible` run on the same Kalman filter's estimate
(``LinearController(law=...)``) with the same feedforward.  The slow law's own rigid
feedforward :math:`M_s\ddot\theta^*/N` would count the reference's inertia torque a
second time on top of the model-based table (which holds it, and the beam's and the
gear's share): the law is given the reference with its acceleration column zeroed, so
its torque is feedback only.  The fast law reads the estimated deviation of the fast
states from the planned ones (the exact reference replaces the quasi-steady values of
the paper's eqs. 15-16).  The estimated disturbance is not cancelled: rejecting E is
the sliding-mode law's job.

The servo (``feedback = "servo"``, the sine's): a hub servo on the two encoders
(:mod:`flexarm.control.hub_loop`) on the same feedforward tables, its joint reference
shifted by a plug-in internal model (:mod:`flexarm.control.reference_shift`) at the
reference's harmonics where the payload range's ends would leave at least one
joint-encoder count of hub error, its poles placed at -5 / t_join on the controller's
model, its bandwidth the max-min of the loop's least decay over the payload and
gear-stiffness ends (:func:`_servo_design`).  It does not read the beam and does not
damp it.

Designs are cached in-process per (model, sensors, task, rules, feedback): a sweep keeps
the controller's nominal model at every point and designs once per worker.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, replace

import numpy as np

from ..arm import ArmModel
from ..arm import kernel as pk
from ..arm.drive import Drive
from ..errors import ConfigError, DesignError
from . import analysis, payload, payload_adaptation
from . import feedforward as ff
from . import transition as tr
from .analysis import clamped_frequencies
from .design import RIG_TORQUE_LIMIT, design_flexible
from .estimation import KalmanFilter, check_observable, estimator_model
from .faults import jump_bounds
from .friction import STILL_SAMPLES, TORQUE_NOISE, friction_direction, friction_settings, rest_speed
from .friction_stop import stop_design
from .hub_loop import hub_loop_blocks
from .lqg import RegulatorRules, RigController, design_regulator, grid_max, min_damping, realization
from .lti import Feedforward
from .reference_shift import plug_in_resonators
from .references import MoveSequence, PlannedReference, Sine, move_starts, sequence_legs

__all__ = ["RigTask", "RigRules", "design_rig", "rig_feedforward", "FILTER_RULES",
           "REFERENCE_STATES", "FEEDBACKS", "LINK_NOISE_RULES"]

FILTER_RULES = ("all", "flexible", "none")
LINK_NOISE_RULES = ("robust", "robust_undamped", "separation", "none")
REFERENCE_STATES = ("plan", "simulated")
FEEDBACKS = ("auto", "lqg", "composite", "servo")
#: why ``feedback = "auto"`` gives a move the LQG
AUTO_MOVE = "a move: the servo has no internal model to hold it"
#: the payload range a design holds by default: the model's tip mass +-25 %
PAYLOAD_SPREAD = 0.25


TASK_KINDS = ("sine", "rest_to_rest", "sequence", "path")


@dataclass(frozen=True)
class RigTask:
    """What the arm must do, over ``duration`` s.

    ``kind``:

    * "sine": theta* = offset + amplitude sin(2 pi frequency t + phase) (rad, Hz), joined
      from rest at 0 (:meth:`sine`);
    * "rest_to_rest": from ``start`` to ``end`` (rad) in ``move_duration`` s from ``t0``
      (:meth:`rest_to_rest`);
    * "sequence": rest-to-rest moves through ``waypoints`` (rad), move i lasting
      ``move_durations[i]`` s, the hub held ``holds[i]`` s between moves i and i + 1,
      from ``t0`` (:meth:`sequence`);
    * "path": a given smooth path from rest to rest through ``samples`` ((t...), (theta...)),
      e.g. a CSV file's, the beam's vibration at its end suppressed (:meth:`path`).

    Every kind but the sine is a *move*: it ends at rest, at :attr:`move_end`.
    """

    kind: str
    duration: float = 5.0
    amplitude: float = 2.0
    frequency: float = 1.0
    start: float = 0.0
    end: float = 1.0
    t0: float = 0.0
    move_duration: float = 1.0
    phase: float = 0.0
    offset: float = 0.0
    waypoints: tuple = ()
    move_durations: tuple = ()
    holds: tuple = ()
    samples: tuple = ()
    label: str = ""

    def __post_init__(self):
        if self.kind not in TASK_KINDS:
            raise ConfigError(f"rig task {self.kind!r} is not known; choose one of "
                              + ", ".join(TASK_KINDS))
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ConfigError(f"simulation.duration = {self.duration} is out of range: must "
                              "be > 0 (s)")
        if self.kind == "sequence":
            # the same moves as the reference of that name: its checks
            MoveSequence(self.waypoints, self.move_durations, self.holds, self.t0)
        if self.kind != "sine" and self.move_end > self.duration:
            raise ConfigError(f"simulation.duration = {self.duration:g} s ends before the "
                              f"move does ({self.move_end:g} s)")

    @classmethod
    def sine(cls, amplitude=2.0, frequency=1.0, duration=5.0, phase=0.0, offset=0.0
             ) -> RigTask:
        return cls("sine", float(duration), float(amplitude), float(frequency),
                   phase=float(phase), offset=float(offset))

    @property
    def sine_reference(self) -> Sine:
        """The sine the task joins (a sine task's)."""
        return Sine(self.amplitude, self.frequency, self.phase, self.offset)

    @classmethod
    def rest_to_rest(cls, start=0.0, end=1.0, t0=0.0, move_duration=1.0,
                     duration=3.5) -> RigTask:
        return cls("rest_to_rest", float(duration), start=float(start), end=float(end),
                   t0=float(t0), move_duration=float(move_duration))

    @classmethod
    def sequence(cls, waypoints, move_durations, holds, t0=0.0, duration=None) -> RigTask:
        """Moves through ``waypoints``; ``move_durations`` and ``holds`` may be one number
        for all.  ``duration`` defaults to the last move's end + 2.5 s (the settle time
        and the residual window)."""
        w, md, hd = sequence_legs(waypoints, move_durations, holds)
        end = float(t0) + sum(md) + sum(hd)
        return cls("sequence", float(end + 2.5 if duration is None else duration),
                   start=w[0] if w else 0.0, end=w[-1] if w else 0.0, t0=float(t0),
                   waypoints=w, move_durations=md, holds=hd)

    @classmethod
    def path(cls, t, theta, duration=None, label="") -> RigTask:
        """A given path through the samples (t_k, theta_k) (a CSV file's), from rest to
        rest; ``duration`` defaults to its end + 2.5 s."""
        t = tuple(float(v) for v in t)
        th = tuple(float(v) for v in theta)
        if len(t) < 3 or len(t) != len(th):
            raise ConfigError(f"{label or 'reference.file'}: give at least 3 samples of t "
                              "and theta")
        return cls("path", float(t[-1] + 2.5 if duration is None else duration),
                   start=th[0], end=th[-1], t0=t[0], move_duration=t[-1] - t[0],
                   samples=(t, th), label=str(label))

    @property
    def is_move(self) -> bool:
        """A task that ends at rest (every kind but the sine)."""
        return self.kind != "sine"

    @property
    def moves(self) -> list:
        """(start angle, end angle, start time, duration) of each move."""
        if self.kind == "sequence":
            starts = move_starts(self.t0, self.move_durations, self.holds)
            return [(self.waypoints[i], self.waypoints[i + 1], t, T)
                    for i, (t, T) in enumerate(zip(starts, self.move_durations, strict=True))]
        if self.kind in ("rest_to_rest", "path"):
            return [(self.start, self.end, self.t0, self.move_duration)]
        return []

    @property
    def move_end(self) -> float:
        if self.kind == "sequence":
            a, b, t, T = self.moves[-1]
            return t + T
        return self.t0 + self.move_duration


@dataclass(frozen=True)
class RigRules:
    """The knobs of the rules; their defaults are the rules (``docs/rig.md``).

    ``e_amplitude`` (rad/s^2) and ``e_frequency`` (rad/s): the disturbance class the
    estimator is told about (the issue's E(t) = 20 sin t); ``payload_range`` (kg) and
    ``payload_models``: the payloads the design must hold (the rest-to-rest path's design
    payloads are its Chebyshev nodes, the robust rules' plants its ends); None: by rule
    from the controller's model (:meth:`for_model`);
    ``reference_state``: "plan" (the planned path's states) or "simulated" (the nominal
    model's own response to the held table, the held torque's effect included);
    ``settle_time``: after a move, the time by which its ring must have died out (the
    residual metric's window starts there; the closed-loop plan's too); ``gear_range``:
    the factors on the gear stiffness the servo's bandwidth rule keeps stable
    (``feedback = "servo"`` only); ``friction_max``: the bound on the motor-side friction
    the compensation is told (N m, :mod:`flexarm.control.friction`);
    ``stiffness_curve``: the drive's nominal three-segment curve (K1, K2, K3, T1, T2; N m/rad
    and N m at the joint, the catalogue's) whose twist the feedforward follows, None for
    the model's linear spring (the linear loop is designed on the model's K either way);
    ``identify_payload``: identify the payload online from the strain gauge and the
    accelerometer (:mod:`flexarm.control.payload`; a sine task; the estimate is
    recorded); ``adapt_payload``: with it, move the feedforward onto the identified
    payload's plan at t_join / 2 (:mod:`flexarm.control.payload_adaptation`), on a grid
    of plans ``adapt_refinement`` times finer than the identification family (4: some
    30 s of design for Table I; 1: 10 s, and up to 0.87 mm of tip vibration between
    members near the 3:1 resonance).
    """

    sample_time: float = 1e-3
    torque_limit: float | None = RIG_TORQUE_LIMIT
    dist_order: int = 2
    e_amplitude: float = 20.0
    e_frequency: float = 1.0
    link_noise: str = "robust"
    robust_damping: float = 0.001
    filters: str = "all"
    post_filter_noise: float = 1.0
    separation: float = 2.0
    integral: bool = True
    internal_model: bool = True
    anti_windup: bool = True
    r: float | None = None
    payload_range: tuple | None = None
    payload_models: int = 5
    t_join: float | None = None
    reference_state: str = "plan"
    settle_time: float = 0.5
    gear_range: tuple = (0.7, 1.5)
    friction_max: float = 0.0
    stiffness_curve: tuple | None = None
    identify_payload: bool = False
    adapt_payload: bool = False
    adapt_refinement: int = payload_adaptation.REFINEMENT

    def __post_init__(self):
        r = self.adapt_refinement
        if not (isinstance(r, int) and not isinstance(r, bool)
                and 1 <= r <= payload_adaptation.MAX_REFINEMENT):
            raise ConfigError(f"controller.rig.adapt_refinement = {r!r} is out of range: an "
                              f"integer from 1 to {payload_adaptation.MAX_REFINEMENT} (the "
                              "plans' grid, the identification family's spacing divided by "
                              "it)")
        if self.adapt_payload and not self.identify_payload:
            raise ConfigError("controller.rig.adapt_payload = true needs "
                              "controller.rig.identify_payload = true: it adapts to the "
                              "identified payload")
        if self.stiffness_curve is not None:
            curve = tuple(self.stiffness_curve)
            if len(curve) != 5 or not all(isinstance(v, int | float)
                                          and not isinstance(v, bool) for v in curve):
                raise ConfigError(f"controller.rig.stiffness_curve = {self.stiffness_curve!r} "
                                  "is not allowed: give [K1, K2, K3, T1, T2] (N m/rad, N m), "
                                  "'drive' or 'linear'")
            try:
                Drive(stiffness_curve="three_segment", K1=curve[0], K2=curve[1],
                      K3=curve[2], T1=curve[3], T2=curve[4])
            except ConfigError as exc:
                raise ConfigError("controller.rig.stiffness_curve: "
                                  + str(exc).replace("drive.", "")) from None
            object.__setattr__(self, "stiffness_curve", tuple(float(v) for v in curve))
        if self.link_noise not in LINK_NOISE_RULES:
            raise ConfigError(f"controller.rig.link_noise = {self.link_noise!r} is not "
                              "allowed; choose one of " + ", ".join(LINK_NOISE_RULES))
        if self.link_noise == "robust_undamped" and not self.robust_damping > 0:
            raise ConfigError(f"controller.rig.robust_damping = {self.robust_damping} is out "
                              "of range for link_noise = 'robust_undamped': must be > 0 "
                              "(it sets the decay the loop must give the undamped beam)")
        if self.filters not in FILTER_RULES:
            raise ConfigError(f"controller.rig.filters = {self.filters!r} is not allowed; "
                              "choose one of " + ", ".join(FILTER_RULES))
        if self.reference_state not in REFERENCE_STATES:
            raise ConfigError(f"controller.rig.reference_state = {self.reference_state!r} is "
                              "not allowed; choose one of " + ", ".join(REFERENCE_STATES))
        if self.payload_range is not None:
            lo, hi = self.payload_range
            if not (0 <= lo <= hi and 0 < hi and math.isfinite(hi)):
                raise ConfigError(f"controller.rig.payload_min, payload_max = {lo:g}, {hi:g} "
                                  "are out of range: need 0 <= payload_min <= payload_max, "
                                  "payload_max > 0 (kg)")
        if not (math.isfinite(self.settle_time) and 0.01 <= self.settle_time <= 10):
            raise ConfigError(f"controller.rig.settle_time = {self.settle_time} is out of "
                              "range: allowed 0.01 to 10 (s)")
        g_lo, g_hi = self.gear_range
        if not (0 < g_lo <= 1 <= g_hi and math.isfinite(g_hi)):
            raise ConfigError(f"controller.rig.gear_range = {self.gear_range} is out of "
                              "range: need 0 < low <= 1 <= high (factors on the model's gear "
                              "stiffness)")
        fmax = self.friction_max
        if not (isinstance(fmax, int | float) and math.isfinite(fmax) and fmax >= 0
                and (self.torque_limit is None or fmax < self.torque_limit)):
            raise ConfigError(f"controller.rig.friction_max = {fmax!r} is out of range: need "
                              "0 <= friction_max < the torque limit (N m, motor side)")
        if not 1 <= self.payload_models <= 8:
            raise ConfigError(f"controller.rig.payload_models = {self.payload_models} is out "
                              "of range: 1 to 8")

    @property
    def nominal_drive(self) -> Drive | None:
        """The drive whose stiffness curve the feedforward inverts (None: linear)."""
        if self.stiffness_curve is None:
            return None
        K1, K2, K3, T1, T2 = self.stiffness_curve
        return Drive(stiffness_curve="three_segment", K1=K1, K2=K2, K3=K3, T1=T1, T2=T2)

    def without_compensation(self) -> RigRules:
        """These rules with the friction compensation and the payload identification
        off: what the design (its plan, its estimator, its regulator) and its caches
        depend on; both are set on the finished controller (:func:`design_rig`)."""
        return replace(self, friction_max=0.0, identify_payload=False, adapt_payload=False)

    def for_model(self, model) -> RigRules:
        """These rules with every range that depends on the arm resolved against the
        controller's model: the payload range, unless given, is the model's tip mass
        times [1 - PAYLOAD_SPREAD, 1 + PAYLOAD_SPREAD]; a model without payload may pick
        one up, so its range is [0, PAYLOAD_SPREAD x the beam's mass]."""
        if self.payload_range is not None:
            return self
        m = float(model.params.tip_mass)
        if m > 0:
            rng = ((1.0 - PAYLOAD_SPREAD) * m, (1.0 + PAYLOAD_SPREAD) * m)
        else:
            rng = (0.0, PAYLOAD_SPREAD * float(model.params.beam_mass))
        return replace(self, payload_range=rng)


def _hold_response(model, tau, x0, Ts):
    """The model's own response to the held table, at the samples (no disturbance), and
    its accelerations under the torque held over the sample before (what the rig's
    accelerometer reads)."""
    arrays = model.kernel_arrays()
    dp = np.zeros(5)
    n_sub = max(1, math.ceil(Ts * model.max_frequency / 0.5 - 1e-9))
    h = Ts / n_sub
    x = np.array(x0, float)
    work = np.empty((5, x.size))
    X = np.empty((tau.size, x.size))
    dX = np.empty((tau.size, x.size))
    held = 0.0
    for k in range(tau.size):
        X[k] = x
        pk.rhs(k * Ts, x, held, *arrays, dp, 0, dX[k])
        pk.rk4_steps(k * Ts, x, float(tau[k]), h, n_sub, *arrays, dp, 0, work)
        held = float(tau[k])
    return X, dX


#: s: a sine task longer than this tabulates its feedforward for two periods after the
#: join and repeats the last (60 s at 1 kHz: 60,000 rows of 13 values, 6 MB)
SINE_TABLE_SECONDS = 60.0


def _tables(model, path, task: RigTask, rules: RigRules, margin):
    """The inverse-dynamics table and the tabulated reference of a hub path."""
    Ts = rules.sample_time
    if task.kind == "sine":
        length = task.duration + Ts
        period = 1.0 / task.frequency
        P = period / Ts
        if abs(P - round(P)) <= 1e-9 * P and task.duration > SINE_TABLE_SECONDS:
            # a long sine of a whole number of samples per period: the tables end two
            # periods after the join and repeat their last period past it
            # (lti.LinearController.past_end), so that their memory is the task's, not the
            # run's duration.  Not for a short one: the window repeated carries the
            # plan's residual beam motion (<= 1 um at the tip), which does not repeat, and
            # each wrap kicks the loop by its change over a period (measured: the sine's
            # hub error at 0.15 kg 0.00209 -> 0.00215 deg)
            length = min(task.duration, _t_join(task, rules) + 2.0 * period) + Ts
        t_ref = Ts * np.arange(round(length / Ts) + 1)
        ref = PlannedReference.from_path(path, t_ref, "start from rest onto the sine",
                                         sine=task.sine_reference)
    else:
        # after the move the table is zero and the reference at rest: it holds its last row
        length = task.move_end + 0.5
        t_ref = Ts * np.arange(round(length / Ts) + 1)
        what = {"rest_to_rest": "planned rest-to-rest move",
                "sequence": "planned sequence of moves",
                "path": "given path, its vibration suppressed"}[task.kind]
        times = (tuple((t0, t0 + T) for _, _, t0, T in task.moves)
                 if task.kind == "sequence" else None)
        ref = PlannedReference.from_path(path, t_ref, what, start=task.start, end=task.end,
                                         t_move_end=task.move_end, move_times=times)
    limit = rules.torque_limit
    tab = ff.inverse_dynamics(model, path, length, Ts, torque_limit=limit,
                              margin=margin if limit else 0.0, drive=rules.nominal_drive)
    if task.is_move:
        # the beam's planned deflection, which a move's run is measured against
        ref = replace(ref, planned_tip=np.asarray(model.tip_deflection(tab.x)),
                      planned_dt=Ts)
    return tab, ref


def _t_join(task: RigTask, rules: RigRules) -> float:
    """The sine's start joins the sine after this (s): ``rules.t_join``, by rule one
    period."""
    return rules.t_join if rules.t_join is not None else 1.0 / task.frequency


def with_coefficients(path, coefficients):
    """The planned path with its transitions' correction coefficients replaced (the
    transitions' in order, one after the other)."""
    pieces = list(path.pieces)
    c = np.asarray(coefficients, float)
    j = 0
    for i, p in enumerate(pieces):
        if isinstance(p, tr.SplineTransition):
            n = p.D.shape[1]
            pieces[i] = p.with_coefficients(c[j:j + n])
            j += n
    return ff.PiecewisePath(path.breaks, pieces, label=path.label)


@functools.lru_cache(maxsize=32)
def _orbit(params, n_modes, nonlinearity, sine: Sine):
    """The beam's periodic orbit under the sine on a model (cached: the plan and the
    servo's harmonic rule both need the nominal one)."""
    return ff.periodic_orbit(ArmModel(params, n_modes, nonlinearity), sine)


@functools.lru_cache(maxsize=16)
def _plan(params, n_modes, nonlinearity, task: RigTask, rules: RigRules):
    """The feedforward plan of a task on the controller's model (cached)."""
    tic = time.perf_counter()
    model = ArmModel(params, n_modes, nonlinearity)
    Ts = rules.sample_time
    margin = model.slow_inertia * rules.e_amplitude / params.gear_ratio
    limit = rules.torque_limit
    if task.kind == "sine":
        sine = task.sine_reference
        if limit:
            # the sine itself first: a reference the limit cannot follow is refused as such,
            # not as the resonance of the beam it would excite
            ff.inverse_dynamics(model, sine, 1.0 / task.frequency, Ts, torque_limit=limit,
                                margin=margin, drive=rules.nominal_drive)
        orbit = _orbit(params, n_modes, nonlinearity, sine)
        plan = tr.start_from_rest([model], sine, t_join=rules.t_join, orbits=[orbit])
        models = [model]
    else:
        lo, hi = rules.payload_range
        # a given path is the user's: the correction that stills the beam is held to the
        # least change of it, on the nominal payload alone (robust over the range it
        # swung the hub 0.2 rad off a 1 rad, 4 s path); the feedback damps the rest
        k = 1 if task.kind == "path" else rules.payload_models
        pay = [params.tip_mass] if k == 1 else [float(m) for m in
                                                tr.chebyshev_payloads(lo, hi, k)]
        models = [model.with_params(tip_mass=m) for m in pay]
        torque = limit - margin if limit else None
        if task.kind == "path":
            t, th = task.samples
            given = ff.SamplePath(t, th, task.label)
            plan = tr.suppress_vibration(models, given, t[0], t[-1], nominal=model,
                                         label=task.label)
        elif task.kind == "sequence":
            moves = task.moves
            plan = tr.plan_moves(models, task.waypoints, [m[2] for m in moves],
                                 [m[3] for m in moves], nominal=model, torque=torque)
        else:
            plan = tr.rest_to_rest(models, task.start, task.end, task.t0,
                                   task.move_duration, nominal=model, torque=torque)
    tab, ref = _tables(model, plan.path, task, rules, margin)
    # the plan is only as good as its model: say which it was (by default the controller's
    # model is the plant's default, "elastica", the most accurate of flexarm's links)
    info = {"feedforward_model": nonlinearity, "feedforward_n_modes": int(n_modes),
            "feedforward_peak_torque_Nm": tab.info["peak_torque_Nm"],
            "feedforward_torque_tv_per_s": tab.info["torque_tv_per_s"],
            "plan_iterations": plan.iterations,
            "plan_residual_tip_m": [float(v) for v in plan.residual_tip],
            "plan_payloads_kg": [float(m.params.tip_mass) for m in models],
            "payload_range_kg": [float(v) for v in rules.payload_range],
            "plan_coefficients": [float(v) for v in plan.coefficients],
            "plan_jerk_norm": plan.jerk_norm,
            "plan_path_deviation_rad": plan.path_deviation,
            # private (not in the settings): the closed-loop plan searches along them
            "_plan_jerk_directions": plan.jerk_directions,
            "torque_margin_Nm": float(margin), "plan_seconds": time.perf_counter() - tic}
    return tab, ref, info, plan.path


def rig_feedforward(model, task: RigTask, rules: RigRules = RigRules()):
    """(FeedforwardPlan, PlannedReference, info) of a task on the controller's model."""
    return _plan(model.params, model.n_modes, model.nonlinearity, task,
                 rules.for_model(model))[:3]


def rig_plan_path(model, task: RigTask, rules: RigRules = RigRules()):
    """The planned hub path of a task on the controller's model: the one its feedforward
    tabulates (cached with it)."""
    return _plan(model.params, model.n_modes, model.nonlinearity, task,
                 rules.without_compensation().for_model(model))[3]


def _filters(sensors, rules, a):
    if sensors.ideal or rules.filters == "none":
        return None
    chans = [i for i, c in enumerate(sensors.channels)
             if rules.filters == "all" or c.kind in ("strain_gauge", "accelerometer")]
    return {i: a for i in chans}


def _hub_channel(sensors):
    if sensors.ideal:
        return 1
    kinds = [c.kind for c in sensors.channels]
    return kinds.index("joint_encoder") if "joint_encoder" in kinds else None


def _smallest(measure, target, lo, hi, iters=30):
    """The smallest S in [lo, hi] with measure(S) >= target: a scan every half decade for
    the first value that meets it (the measures need not be monotone), then bisection in
    log S below it.  Returns (S, measure(S)); (hi, measure(hi)) if none meets it."""
    grid = np.logspace(np.log10(lo), np.log10(hi), int(2 * np.log10(hi / lo)) + 1)
    prev = None
    for S in grid:
        if measure(S) >= target:
            break
        prev = S
    else:
        return float(hi), measure(hi)
    if prev is None:
        return float(S), measure(S)
    a, b = np.log(prev), np.log(S)
    for _ in range(iters):
        c = 0.5 * (a + b)
        if measure(np.exp(c)) >= target:
            b = c
        else:
            a = c
    return float(np.exp(b)), measure(np.exp(b))


def _separation_measure(em0, band, Ts):
    """The estimator's least damping below ``band`` (the prototype's rule)."""
    def zeta(S):
        kf = KalmanFilter.design(em0.with_tip_force(S), observable_check=False)
        return min_damping(kf.poles, band, Ts, oscillatory_only=True)
    return zeta


def robustness_plants(model, rules: RigRules):
    """The plants the robust link-noise rules keep stable: the controller's model with
    the payload at either end of the stated range, at the damping floor ("robust") or
    undamped ("robust_undamped": TABLE I's beam has no modal damping at all)."""
    lo, hi = rules.for_model(model).payload_range
    zeta = 0.0 if rules.link_noise == "robust_undamped" else max(rules.robust_damping, 0.0)
    return [ArmModel(model.params.replace(tip_mass=m, modal_damping=zeta), model.n_modes,
                     model.nonlinearity) for m in (lo, hi)]


def own_decay(plant_model, sampled_Phi, Ts, damping_floor=None):
    """The plant's own slowest flexible decay rate (1/s): the least -Re s of the sampled
    plant's poles at or above half its first flexible (free-chain) frequency.

    The rigid-body pair is left out by frequency, not by ``Im s != 0``: on some plants
    (0.25 kg) the double pole at s = 0 splits numerically into a complex pair with
    Im s ~ 1e-5 rad/s and decay ~ 1e-12 /s, which would make any loop's decay ratio
    enormous and the rule vacuous there.  ``damping_floor``: the decay the floor damping
    would give the first flexible mode, zeta_floor omega_1, instead (an undamped plant
    has no decay of its own to compare with)."""
    w1 = float(plant_model.chain_frequencies()[0])
    if damping_floor is not None:
        return float(damping_floor) * w1
    s = np.log(np.linalg.eigvals(sampled_Phi).astype(complex)) / Ts
    return float(np.min(-s.real[np.abs(s) >= 0.5 * w1]))


def _robust_measure(em0, reg, hub, delay, g_aw, plants, Ts, damping_floor=None,
                    settle_rate=None, band=None):
    """The margin of the loop over the robustness plants: the least ratio of a
    closed-loop decay rate to the plant's own slowest flexible decay (>= 1: no payload of
    the range makes the arm ring longer under the feedback than on its own); with
    ``damping_floor`` (undamped plants), to the decay zeta_floor omega_1 the floor would
    give the first mode (>= 1: the feedback alone damps every mode of either end plant
    at least as well as the floor damps the slowest).  With ``settle_rate`` (a move),
    also the least ratio of the decay rate of a ring in the regulator's band (the poles
    from half the first flexible frequency to ``band``) to ``settle_rate`` (>= 1: a ring
    the move leaves on either end plant has decayed by e within the settle time)."""
    sampled = []
    for pm in plants:
        Pp, Pg, Cp = analysis.sampled_plant(pm, Ts, em0.sensors)
        w1 = float(pm.chain_frequencies()[0])
        sampled.append(((Pp, Pg, Cp), own_decay(pm, Pp, Ts, damping_floor), w1))

    def margin(S):
        kf = KalmanFilter.design(em0.with_tip_force(S), observable_check=False)
        blocks = realization(kf, reg, hub, delay, anti_windup=g_aw)
        worst = np.inf
        for plant, own, w1 in sampled:
            _, z, _ = analysis.block_closed_loop(blocks, Ts, em0.sensors, None, plant)
            decay = -np.log(np.abs(z).max()) / Ts
            worst = min(worst, decay / own)
            if settle_rate is not None:
                s = np.log(z.astype(complex)) / Ts
                ring = (np.abs(s) >= 0.5 * w1) & (np.abs(s) <= band)
                if ring.any():
                    worst = min(worst, float(np.min(-s.real[ring])) / settle_rate)
        return float(worst)
    return margin


def _least_decay(blocks, sampled, Ts, sensors, where=False):
    """The least decay rate (1/s) of the oscillatory poles of the sampled loop of
    ``blocks`` on each of the ``sampled`` plants (:func:`analysis.sampled_plant`; real
    poles are the servo's own and decay fast).  ``where``: also (plant index, the pole's
    frequency rad/s)."""
    worst, at = np.inf, (None, None)
    for i, plant in enumerate(sampled):
        _, z, _ = analysis.block_closed_loop(blocks, Ts, sensors, None, plant)
        s = np.log(z.astype(complex)) / Ts
        s = s[s.imag > 1e-6]
        j = int(np.argmax(s.real))
        if -s.real[j] < worst:
            worst, at = float(-s.real[j]), (i, float(abs(s[j])))
    return (worst, *at) if where else worst


def _harmonic_errors(model, sensors, task: RigTask, rules: RigRules, blocks, nominal,
                     omega_top):
    """(k, e_k): per harmonic k omega_ref of the sine below ``omega_top`` (rad/s),
    the largest hub error (rad) that the payload range's ends would leave at it through
    the servo ``blocks`` without an internal model: the steady torque of each end's own
    periodic orbit minus the controller's model's (the feedforward's), at that harmonic,
    times the loop's torque-to-joint-reading response on the model (``nominal``: its
    sampled plant)."""
    sine = task.sine_reference
    w_ref = 2.0 * np.pi * task.frequency
    Ts = rules.sample_time
    k = np.arange(1, int(np.floor(omega_top / w_ref)) + 1)

    def orbit_torque(m):
        mm = model.with_params(tip_mass=m)
        try:
            orbit = _orbit(mm.params, mm.n_modes, mm.nonlinearity, sine)
        except DesignError as e:
            raise DesignError("controller.rig.feedback = 'servo' chooses its harmonics on "
                              f"the orbits at the payload range's ends, and at {m:g} kg "
                              "there is none (controller.rig.payload_min / payload_max; "
                              f"an internal resonance?): {e}") from None
        plan = ff.inverse_dynamics(mm, sine, 1.0 / task.frequency, Ts, z0=orbit.z0,
                                   torque_limit=None, hold_compensation=False)
        return plan.t, plan.tau_point

    t, tau0 = orbit_torque(model.params.tip_mass)
    # one period of samples (to the nearest sample: the difference of two orbits' torques
    # leaks little): the Fourier coefficient of the difference at each harmonic
    basis = np.exp(-1j * np.outer(k * w_ref, t)) * (2.0 / t.size)
    S = np.abs(analysis.block_torque_response(blocks, Ts, sensors, model, k * w_ref,
                                              _hub_channel(sensors), nominal))
    worst = np.zeros(k.size)
    for m in rules.payload_range:
        if m != model.params.tip_mass:
            worst = np.maximum(worst, S * np.abs(basis @ (orbit_torque(m)[1] - tau0)))
    return k, worst


def _servo_design(model, sensors, task: RigTask, rules: RigRules):
    """The hub servo with a plug-in internal model (``feedback = "servo"``), by the rules:

    * internal model (sine, ``internal_model``): resonators at the reference's harmonics
      below the second clamped frequency at which the payload range's ends' steady orbit
      torque, mis-planned by the nominal feedforward, would leave at least one
      joint-encoder count of hub error through the servo at 2 omega_cl1
      (:func:`_harmonic_errors`), their poles placed at -sigma = -5 / t_join on the
      controller's model: settled to e^-5 within the start's join;
    * omega_0: the value in [2 omega_cl1, omega_cl2] that maximises the least decay rate
      of the loop's oscillatory poles on the robustness plants (the payload range's ends,
      and the gear stiffness at the ends of ``gear_range``, modal damping
      ``robust_damping``), the internal model included: the first clamped mode wants a
      stiff servo, the second a soft one, and a softer gear takes phase from the second;
    * anti-windup: the first integral bleeds a fraction 1 - exp(-omega_0 Ts) of the cut
      torque per sample.
    """
    # a computation delay (sensors.delay = 1) is in every loop closed here
    # (analysis.block_closed_loop): the bandwidth rule, the internal model's placement
    # and the harmonic errors all see the torque one sample late
    Ts = rules.sample_time
    wcl = clamped_frequencies(model)
    if wcl.size < 2:
        raise DesignError("controller.rig.feedback = 'servo' brackets its bandwidth by the "
                          "first two clamped beam modes: it needs a model with n >= 2 modes")
    nominal = analysis.sampled_plant(model, Ts, sensors)
    omegas, decay, counts = [], None, {}
    if task.kind == "sine" and rules.internal_model:
        soft = hub_loop_blocks(model, sensors, 2.0 * wcl[0], Ts)
        ch = sensors.channels[_hub_channel(sensors)]
        # the smallest hub error the joint encoder tells from none
        tol = max(ch.resolution, ch.noise_std, 1e-9)
        k, err = _harmonic_errors(model, sensors, task, rules, soft, nominal, wcl[1])
        w_ref = 2 * np.pi * task.frequency
        omegas = [float(i * w_ref) for i, e in zip(k, err, strict=True) if e >= tol]
        counts = {str(int(i)): float(e / tol) for i, e in zip(k, err, strict=True)}
        t_join = _t_join(task, rules)
        decay = 5.0 / t_join
    K = model.params.gear_stiffness
    ends = ([{"tip_mass": m} for m in rules.payload_range]
            + [{"gear_stiffness": g * K} for g in rules.gear_range])
    # sampled once: the search below closes the loop on them some sixty times
    damping = max(rules.robust_damping, 0.0)
    sampled = [analysis.sampled_plant(model.with_params(modal_damping=damping, **e), Ts,
                                      sensors) for e in ends]

    def anti_windup(w0):
        return 1.0 - math.exp(-w0 * Ts) if rules.anti_windup else 0.0

    def blocks_at(w0):
        bl = hub_loop_blocks(model, sensors, w0, Ts, anti_windup=anti_windup(w0))
        if omegas:
            bl = plug_in_resonators(bl, sensors, model, Ts, omegas, decay, plant=nominal)
        return bl

    grid = np.linspace(math.log(2.0 * wcl[0]), math.log(wcl[1]), 25)
    log_w0, least, _ = grid_max(
        lambda x: _least_decay(blocks_at(math.exp(x)), sampled, Ts, sensors), grid, 30)
    w0 = math.exp(log_w0)
    if not least > 0:
        _, i, w = _least_decay(blocks_at(w0), sampled, Ts, sensors, where=True)
        e = ends[i]
        plant = (f"the tip mass at {e['tip_mass']:.3g} kg" if "tip_mass" in e else
                 f"the gear stiffness at x{e['gear_stiffness'] / K:.3g}")
        im = "with" if omegas else "without"
        raise DesignError("controller.rig.feedback = 'servo' cannot hold this arm stable: "
                          "the hub servo does not damp the beam, and at every bandwidth in "
                          f"[{2 * wcl[0]:.4g}, {wcl[1]:.4g}] rad/s a beam mode grows on a "
                          f"robustness plant {im} an internal model (at best, {w0:.4g} "
                          f"rad/s: the mode at {w:.4g} rad/s grows at {-least:.3g} /s with "
                          f"{plant}, modal damping {damping:g}; controller.rig.payload_min /"
                          " payload_max, gear_min / gear_max); feedback = 'lqg' damps it")
    info = {"servo_omega_0": w0, "servo_least_decay_per_s": least,
            "servo_bracket": [2.0 * float(wcl[0]), float(wcl[1])],
            "clamped_frequencies": [float(w) for w in wcl],
            "internal_model_harmonics": omegas, "internal_model_decay_per_s": decay,
            "internal_model_error_counts": counts,
            "anti_windup_fraction": anti_windup(w0)}
    return blocks_at(w0), info


def _reference_tables(model, sensors, tab, rules: RigRules, delay: int):
    """(x_ref, z_ref, tau) of a table: the plan's states, or the model's own held response
    to the table; the reference's measurement; the torque, shifted by the delay."""
    x_ref = tab.x
    if rules.reference_state == "simulated":
        X, dX = _hold_response(model, tab.tau, tab.x[0], rules.sample_time)
        x_ref = X
        if sensors.ideal:
            z_ref = X.copy()
        else:
            nd = model.n_modes + 2
            z_ref = np.array([sensors.exact(model, x, acc=dx[nd:])
                              for x, dx in zip(X, dX, strict=True)])
    else:
        z_ref = tab.for_controller(sensors).z
    tau = tab.tau[delay:] if delay else tab.tau
    return x_ref, z_ref, tau


def _law_tables(feedback, model, x_ref, z_ref, tau, ref):
    """The feedforward tables (tau, x, z) the block reads, and the reference the law or
    the run is measured against.  The composite's law reads x_rigid + (estimated deviation
    from the planned state): its slow part the hub error, its fast part the fast states'
    deviation from the plan's; its reference has no M_s ddtheta*/N (the table holds it)."""
    if feedback != "composite":
        return (tau, x_ref, z_ref), ref
    N = model.params.gear_ratio
    nd = model.n_modes + 2
    xr = np.zeros_like(x_ref)
    xr[:, 1], xr[:, nd + 1] = x_ref[:, 1], x_ref[:, nd + 1]
    xr[:, 0], xr[:, nd] = N * x_ref[:, 1], N * x_ref[:, nd + 1]
    tab_ref = ref.table.copy()
    tab_ref[:, 3] = 0.0
    law_ref = replace(ref, table=tab_ref, source=ref.source + " (law: no acceleration term)")
    return (tau, xr, z_ref), law_ref


_SHARED = ("model", "Ts", "tab", "ref", "ff_info", "path", "m", "sigma_w", "S_w", "w1", "w2", "w_f",
           "a", "filters", "kf", "reg", "zeta_reg", "delay", "g_aw", "hub", "S_F",
           "link_measure", "x_ref", "z_ref", "tau")


@functools.lru_cache(maxsize=16)
def _shared_design(params, n_modes, nonlinearity, sensors, task: RigTask, rules: RigRules):
    """The part of a rig design both feedbacks share (cached): the plan, the Kalman filter
    with its link-noise rule, the regulator, the reference states and measurements."""
    model = ArmModel(params, n_modes, nonlinearity)
    Ts = rules.sample_time
    tab, ref, ff_info, path = _plan(params, n_modes, nonlinearity, task, rules)
    m = rules.dist_order
    sigma_w = model.slow_inertia * rules.e_amplitude / params.gear_ratio * rules.e_frequency**m
    S_w = sigma_w**2 * Ts
    wl = model.chain_frequencies(motor_locked=True)
    w1 = float(wl[0])
    w2 = float(wl[1]) if wl.size > 1 else 10.0 * w1
    w_f = float(np.sqrt(w1 * w2))
    a = float(np.exp(-w_f * Ts))
    filters = _filters(sensors, rules, a)
    em0 = estimator_model(model, sensors, Ts, m, S_w, filters, rules.post_filter_noise)
    check_observable(em0)
    omega_ref = (2 * np.pi * task.frequency if task.kind == "sine" and rules.internal_model
                 else None)
    reg = design_regulator(em0, RegulatorRules(separation=rules.separation,
                                               integral=rules.integral, omega_ref=omega_ref,
                                               r=rules.r))
    zeta_reg = reg.check["min_damping"]
    delay = int(sensors.delay)
    g_aw = 1.0 - float(np.exp(-reg.omega_z * Ts)) if rules.anti_windup else 0.0
    hub = _hub_channel(sensors)
    S_F, link_measure = 0.0, None
    # the tip-force intensity searched over 14 decades about the disturbance's own torque
    # noise seen at the tip, S_w / L^2 (4.7e-6 N^2 s for Table I)
    S_ref = S_w / params.length**2
    S_lo, S_hi = 1e-7 * S_ref, 1e7 * S_ref
    if rules.link_noise == "separation":
        S_F, link_measure = _smallest(_separation_measure(em0, reg.band, Ts), zeta_reg,
                                      S_lo, S_hi)
    elif rules.link_noise in ("robust", "robust_undamped"):
        floor = (max(rules.robust_damping, 0.0) if rules.link_noise == "robust_undamped"
                 else None)
        # a move must also settle: its ring decays by e within the settle time
        settle = 1.0 / rules.settle_time if task.is_move else None
        S_F, link_measure = _smallest(_robust_measure(em0, reg, hub, delay, g_aw,
                                                      robustness_plants(model, rules), Ts,
                                                      floor, settle, reg.band), 1.0,
                                      S_lo, S_hi)
        if link_measure < 1.0:
            # no link-noise intensity meets the rule: say so rather than design silently
            raise DesignError(f"controller.rig.link_noise = {rules.link_noise!r}: no "
                              f"link-noise intensity keeps the end payloads {rules.payload_range}"
                              f" stable as the rule asks (margin {link_measure:.3g} < 1)")
    kf = KalmanFilter.design(em0.with_tip_force(S_F), verify=True)
    x_ref, z_ref, tau = _reference_tables(model, sensors, tab, rules, delay)
    loc = locals()
    return tuple(loc[k] for k in _SHARED)


@functools.lru_cache(maxsize=16)
def _design(params, n_modes, nonlinearity, sensors, task: RigTask, rules: RigRules,
            feedback: str):
    """Everything of a rig design that does not depend on the run (cached).
    ``design_seconds`` is this call's time: the shared part is designed once for both
    feedbacks."""
    tic = time.perf_counter()
    if feedback == "servo":
        return _servo_only(params, n_modes, nonlinearity, sensors, task, rules, tic)
    (model, Ts, tab, ref, ff_info, path, m, sigma_w, S_w, w1, w2, w_f, a, filters, kf, reg,
     zeta_reg, delay, g_aw, hub, S_F, link_measure, x_ref, z_ref, tau) = _shared_design(
        params, n_modes, nonlinearity, sensors, task, rules)
    fftab, law_ref = _law_tables(feedback, model, x_ref, z_ref, tau, ref)
    if feedback == "lqg":
        blocks = realization(kf, reg, hub, delay, anti_windup=g_aw)
        law = None
    else:
        if delay:
            raise ConfigError("controller.rig.feedback = 'composite' runs on the current "
                              "estimate: it needs sensors.delay = 0")
        blocks = realization(kf, None, hub, 0, cancel_disturbance=False, estimate_rows=True)
        fd = design_flexible(model, Ts, torque_limit=None)
        if not fd.stable:
            raise DesignError("design_flexible finds no stable fast gain for the comparison")
        law = ("flexible", fd)
    info = {
        "feedback": feedback, "sample_time": Ts, "torque_limit": rules.torque_limit,
        "dist_order": m, "sigma_w": sigma_w, "S_w": S_w, "S_F": S_F,
        "link_noise_rule": rules.link_noise, "link_noise_measure": link_measure,
        "kf_min_damping": min_damping(kf.poles, reg.band, Ts, oscillatory_only=True),
        "omega_1_locked": w1, "omega_2_locked": w2,
        "omega_f": w_f if filters else None, "filter_pole": a if filters else None,
        "filtered_channels": sorted(filters) if filters else [],
        "r": reg.r, "omega_c": reg.omega_c, "omega_z": reg.omega_z,
        "k_c": model.slow_inertia * reg.omega_c**2,
        "harmonics": list(reg.omegas), "regulator_min_damping": zeta_reg,
        "anti_windup_fraction": g_aw, "hub_channel": hub, "delay": delay,
        "K_check": reg.check["K_rel_diff_scipy"], "KF_check": kf.check,
        "reference_state": rules.reference_state, **ff_info,
        "design_seconds": time.perf_counter() - tic}
    return {"model": model, "blocks": blocks, "ff": fftab, "x_ref": x_ref, "ref": law_ref,
            "law": law, "kf": kf, "reg": reg, "info": info, "path": path, "delay": delay}


def _servo_only(params, n_modes, nonlinearity, sensors, task, rules, tic):
    """:func:`_design` of ``feedback = "servo"``: the plan and the servo, no estimator or
    regulator (the servo reads the two encoders only)."""
    model = ArmModel(params, n_modes, nonlinearity)
    blocks, servo_info = _servo_design(model, sensors, task, rules)
    tab, ref, ff_info, path = _plan(params, n_modes, nonlinearity, task, rules)
    delay = int(sensors.delay)
    x_ref, z_ref, tau = _reference_tables(model, sensors, tab, rules, delay)
    info = {"feedback": "servo", "sample_time": rules.sample_time,
            "torque_limit": rules.torque_limit, "delay": delay,
            "reference_state": rules.reference_state, **ff_info, **servo_info,
            "design_seconds": time.perf_counter() - tic}
    return {"model": model, "blocks": blocks, "ff": (tau, x_ref, z_ref), "x_ref": x_ref,
            "ref": ref, "law": None, "kf": None, "reg": None, "info": info, "path": path,
            "delay": delay}


def _auto(model, sensors, task, rules, coefficients):
    """``feedback = "auto"``: for a sine, the servo where its rules find a loop that keeps
    every robustness plant stable (it holds the hub closest off the nominal payload,
    docs/rig.md), else the LQG, which damps the beam; for a move, the LQG (the servo has
    no internal model to hold it).  ``info["feedback_rule"]`` says which and why."""
    why = AUTO_MOVE
    if task.kind == "sine":
        try:
            ctrl, info = design_rig(model, sensors, task, rules, "servo", coefficients)
        except (ConfigError, DesignError) as e:
            why = f"the servo cannot be designed: {e}"
        else:
            info["feedback_rule"] = ctrl.info["feedback_rule"] = "auto: the servo"
            return ctrl, info
    ctrl, info = design_rig(model, sensors, task, rules, "lqg", coefficients)
    info["feedback_rule"] = ctrl.info["feedback_rule"] = f"auto: the LQG ({why})"
    return ctrl, info


def design_rig(model, sensors, task: RigTask, rules: RigRules = RigRules(),
               feedback: str = "lqg", coefficients=None):
    """The rig controller on the controller's model for a sensor set and a task.

    Returns (:class:`RigController`, info).  ``feedback`` "lqg" (the design of this
    module), "composite" (the paper's structure on the same estimator, for comparison),
    "servo" (the hub servo with a plug-in internal model, for the sine) or "auto" (the
    servo for a sine where its rules find a stable loop, else the LQG: :func:`_auto`).
    ``coefficients``: the planned path's transition coefficients in place of the plan's
    own (the feedback is the same design; :mod:`flexarm.sim.closed_loop_plan` chooses
    them on the closed loop).  An unobservable sensor set, a reference the torque limit
    cannot follow and a failed plan are refused with one-line errors naming the setting.
    """
    if feedback not in FEEDBACKS:
        raise ConfigError(f"controller.rig.feedback = {feedback!r} is not allowed; choose "
                          "one of " + ", ".join(FEEDBACKS))
    rules = rules.for_model(model)
    if feedback == "auto":
        return _auto(model, sensors, task, rules, coefficients)
    key_sensors = sensors.design_view() if not sensors.ideal else sensors
    d = _design(model.params, model.n_modes, model.nonlinearity, key_sensors, task,
                rules.without_compensation(), feedback)
    (tau, x, z), ref, x_ref, info = d["ff"], d["ref"], d["x_ref"], dict(d["info"])
    if coefficients is not None:
        c = np.asarray(coefficients, float)
        if c.shape != (len(info["plan_coefficients"]),) or not np.all(np.isfinite(c)):
            raise ConfigError(f"design_rig coefficients: {c.size} values given; allowed: "
                              f"{len(info['plan_coefficients'])} finite values (the plan's "
                              "transition coefficients)")
        dmodel = d["model"]
        path = with_coefficients(d["path"], c)
        tab, pref = _tables(dmodel, path, task, rules, info["torque_margin_Nm"])
        x_ref, z_ref, tau0 = _reference_tables(dmodel, key_sensors, tab, rules, d["delay"])
        (tau, x, z), ref = _law_tables(feedback, dmodel, x_ref, z_ref, tau0, pref)
        # the plan's own residual and iterations describe its path, not this one
        info["open_loop_plan"] = {k: info.pop(k) for k in ("plan_iterations",
                                                            "plan_residual_tip_m")}
        info.update(plan_coefficients=[float(v) for v in c],
                    feedforward_peak_torque_Nm=tab.info["peak_torque_Nm"],
                    feedforward_torque_tv_per_s=tab.info["torque_tv_per_s"])
    direction = None
    v_rest = rest_speed(sensors, rules.sample_time)
    if rules.friction_max > 0:
        nd = model.n_modes + 2
        v = x_ref[d["delay"]:d["delay"] + len(tau), nd]
        direction = friction_direction(v, rules.sample_time, v_rest)
    fft = Feedforward(tau, x, z, note=f"model-based, {task.kind.replace('_', '-')}",
                      friction=direction)
    law = None
    if d["law"] is not None:
        law = d["law"][1].composite(model, ref)
    ctrl = RigController(model, d["blocks"], rules.sample_time, sensors, fft,
                         rules.torque_limit, ref, law=law,
                         kf=d["kf"], reg=d["reg"],
                         info=info, name={"lqg": "rig", "composite": "rig_composite",
                                          "servo": "rig_servo"}[feedback],
                         x_reference=x_ref)
    _gate(ctrl, sensors, task, rules, z, d["kf"])
    if rules.friction_max > 0:
        fs = friction_settings(model, task, rules)
        ctrl.configure_friction(fs["friction_max"], fs["memory"], fs["omega_e"],
                                fs["level_var"], fs["disturbance_var"])
        kf = d["kf"]
        kinds = [c.kind for c in sensors.channels] if not sensors.ideal else []
        if kf is not None and "motor_encoder" in kinds:
            nz = d["reg"].Fz.shape[0] if d["reg"] is not None else 0
            ctrl.configure_stuck((kf.em.nx, kf.em.nd), (kf.em.size, nz),
                                 kinds.index("motor_encoder"), STILL_SAMPLES,
                                 TORQUE_NOISE * rules.friction_max)
            fs = {**fs, "stuck_still_samples": STILL_SAMPLES, "rest_speed_rad_per_s": v_rest}
            if task.kind != "sine":
                stop = stop_design(model, sensors, rules.sample_time, rules.settle_time)
                ctrl.configure_stop(stop)
                fs["planned_stop"] = stop.info if stop is not None else None
        info["friction_compensation"] = ctrl.info["friction_compensation"] = fs
    if rules.identify_payload:
        info["payload_identification"] = ctrl.info["payload_identification"] = \
            _identify_payload(ctrl, model, sensors, task, rules)
    return ctrl, dict(info)


def _identify_payload(ctrl, model, sensors, task, rules) -> dict:
    """Online payload identification in the finished controller
    (:mod:`flexarm.control.payload`): the family along its own plan, over its tables."""
    if task.kind != "sine":
        raise ConfigError("controller.rig.identify_payload = true is for a sine task "
                          f"(reference.type = 'sine'; given a {task.kind.replace('_', '-')}): "
                          "the family's beams follow the sine's plan from rest")
    r = rules.for_model(model)
    n = ctrl.table_samples
    fam = payload.payload_family(model, rig_plan_path(model, task, r), (n - 1) * r.sample_time,
                                 r.sample_time, sensors, payload_range=r.payload_range)
    lo, hi = float(fam.masses[0]), float(fam.masses[-1])
    std0 = 0.25 * (hi - lo)
    plans = None
    if r.adapt_payload:
        k = r.adapt_refinement * (fam.masses.size - 1) + 1
        plans = _payload_plans(model.params, model.n_modes, model.nonlinearity, sensors, task,
                               r, tuple(float(m) for m in np.linspace(lo, hi, k)))
    ctrl.configure_payload(fam, float(model.params.tip_mass), std0, payload.MEMORY, plans)
    out = {"family_kg": [float(v) for v in fam.masses],
           "design_range_kg": [float(v) for v in fam.design_range],
           "memory_s": payload.MEMORY, "start_kg": float(model.params.tip_mass),
           "start_std_kg": std0, "channel_errors": [float(v) for v in fam.sigma]}
    if plans is not None:
        out["adaptation"] = plans.info
    return out


@functools.lru_cache(maxsize=8)
def _payload_plans(params, n_modes, nonlinearity, sensors, task, rules, masses):
    """The plans of the payload family (:mod:`flexarm.control.payload_adaptation`):
    switch at t_join / 2, land one period later, on the controller's own tables (cached:
    some thirty seconds of design for Table I's 49 plans)."""
    model = ArmModel(params, n_modes, nonlinearity)
    period = 1.0 / task.frequency
    t_switch = round(0.5 * _t_join(task, rules) / rules.sample_time) * rules.sample_time
    tab, _, _ = rig_feedforward(model, task, rules.without_compensation())
    zref = _reference_tables(model, sensors, tab, rules, 0)[1]
    margin = model.slow_inertia * rules.e_amplitude / model.params.gear_ratio
    limit = rules.torque_limit
    return payload_adaptation.payload_plans(
        model, rig_plan_path(model, task, rules), task.sine_reference, masses, tab.tau,
        zref, sensors, t_switch, t_switch + period, rules.sample_time, rules.payload_range,
        delay=int(sensors.delay), torque_limit=limit, margin=margin if limit else 0.0,
        drive=rules.nominal_drive)


def _gate(ctrl, sensors, task, rules, z_ref, kf):
    """The design's measurement gate (:mod:`flexarm.control.faults`): the jump bounds
    from its reference table, the Kalman filter's predicted measurement where it has one,
    and what its tables do past their end: a move's rest is held, a sine's last period
    repeats (refused when the period is not a whole number of samples)."""
    period, past = 0, "hold"
    if task.kind == "sine":
        P = 1.0 / (task.frequency * rules.sample_time)
        if abs(P - round(P)) <= 1e-9 * P and round(P) <= z_ref.shape[0]:
            period, past = int(round(P)), "wrap"
        else:
            past = "refuse"
    m, nz = ctrl.A.shape[0], sensors.size
    Pz = np.zeros((nz, m + nz))
    if kf is not None:
        Pz[:, :kf.em.nx] = kf.em.C
    else:
        # the servo: each encoder from the other through the gear ratio
        kinds = [c.kind for c in sensors.channels]
        if "motor_encoder" in kinds and "joint_encoder" in kinds:
            iM, iJ = kinds.index("motor_encoder"), kinds.index("joint_encoder")
            N = ctrl.model.params.gear_ratio
            Pz[iJ, m + iM] = 1.0 / N
            Pz[iM, m + iJ] = N
    ctrl.configure_gate(jump_bounds(sensors, z_ref, ctrl.model, rules.torque_limit,
                                    rules.sample_time), Pz, period, past)
