r"""Model-based feedforward from the full nonlinear model: exact inverse dynamics of a
prescribed hub path, periodic orbits, and planned hub paths.

Inverse dynamics
----------------
With the hub angle :math:`\theta^*(t)` prescribed, the beam rows of the equations of
motion are an ODE in :math:`z = (q, \dot q)` driven by the hub's motion, and the hub row
gives the torque the gear must transmit, :math:`F = K\delta + c_J\dot\delta`.  Both come
from the plant's own compiled right-hand side (:mod:`flexarm.control.plan_kernel`), so
every link model of :mod:`flexarm.arm.link` has its exact inverse.  Then
:math:`\delta = F/K` (for :math:`c_J = 0`; with gear damping the quasi-static series
:math:`\delta = F/K - c_J\dot F/K^2 + c_J^2\ddot F/K^3`, valid while
:math:`c_J\omega/K \ll 1`), :math:`\theta_M = N(\theta^* + \delta)` and

.. math::

    \tau_M = J_M N(\ddot\theta^* + \ddot\delta) + F/N + c_M N(\dot\theta^* + \dot\delta).

The beam ODE is integrated by RK4 at :math:`\omega_b h \le 0.05` (:math:`\omega_b` the
fastest hub-held beam frequency): 4 steps per ms at n = 2.  :math:`\dot F, \ddot F` are
central differences on that grid; the term :math:`J_M N\ddot F/K` they feed is about
5e-4 of the torque.  The paths are :math:`C^4` (:math:`\tau_M` contains
:math:`\theta^{*(4)}` through the gear twist), so the torque is continuous.

**A nominal stiffness curve** (``drive``: a :class:`flexarm.arm.drive.Drive` with the
catalogue's three-segment curve, issue 22): :math:`\delta = \varphi(F)`, the curve's
twist of the gear torque (:meth:`~flexarm.arm.drive.Drive.twist`; with gear damping,
:math:`\varphi(F - c_J\dot\delta_0)`, :math:`\delta_0 = \varphi(F)`), and its rates by
differences on the same grid.  The curve's kinks at :math:`T_1, T_2` leave one-step
spikes in :math:`\ddot\delta` of :math:`\dot F\,\Delta(1/K)/h`, of order 0.01 N m at
the motor on the paper's sine, which the hold's average spreads over the sample.  Only
the curve is inverted: lost motion's inverse has an infinite slope at zero torque
(docs/rig.md, "Lost motion").

Zero-order hold
---------------
The table entry of sample k is the average of the continuous torque over
:math:`[t_k, t_k + T_s)` (composite Simpson on the RK4 grid): the impulse of every hold
interval is exact, so the held plant's rigid rate does not drift and there is no
half-sample lag (a point sample at :math:`t_k` leaves 0.36 deg on the paper's sine).
The torque is planned for :math:`\theta^* - T_s^2\ddot\theta^*/12`
(:class:`HoldCompensated`), which removes the :math:`O(T_s^2)` offset the average leaves
at the samples; the reference state stays on :math:`\theta^*`.  No exact discrete inverse
exists in bounded form: the sampled arm has sampling zeros on or outside the unit circle.

Periodic orbits
---------------
:func:`periodic_orbit`: Newton on the period map of the beam under an exactly periodic
hub motion (shooting; finite-difference monodromy on the compiled integrator).  The
planned transitions between paths (a start from rest onto an orbit, a rest-to-rest move)
are :mod:`flexarm.control.transition`'s; the rules behind every setting are in
``docs/rig.md``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import numpy.polynomial.legendre as leg
from scipy.interpolate import make_interp_spline

from ..errors import ConfigError, DesignError
from . import plan_kernel
from .design import RIG_TORQUE_LIMIT
from .lti import Feedforward

__all__ = ["SinePath", "ConstantPath", "PolyPiece", "PiecewisePath", "SamplePath",
           "HoldCompensated",
           "path_from_reference", "HubDrivenBeam", "FeedforwardPlan", "inverse_dynamics",
           "Orbit", "periodic_orbit", "TORQUE_LIMIT"]

#: the rig motor's peak torque, N m
TORQUE_LIMIT = RIG_TORQUE_LIMIT
#: hub-path derivatives the inverse needs (the gear twist brings in theta^(4))
JET_ORDER = 4
#: the RK4 step of the beam under the hub: omega_b h <= this (local error ~ 3e-9 relative)
OMEGA_H = 0.05


# --- hub paths: jets (theta and its derivatives) at arrays of times ---------------------
class SinePath:
    """theta(t) = amplitude sin(2 pi frequency t + phase) + offset; periodic."""

    breaks = ()

    def __init__(self, amplitude=2.0, frequency=1.0, phase=0.0, offset=0.0):
        self.amplitude, self.frequency = float(amplitude), float(frequency)
        self.phase, self.offset = float(phase), float(offset)
        if not (self.frequency > 0 and math.isfinite(self.frequency)):
            raise ConfigError(f"reference.frequency = {frequency} is out of range: must be "
                              "> 0 (Hz)")
        self.period = 1.0 / self.frequency

    def jet(self, t, order=JET_ORDER):
        t = np.atleast_1d(np.asarray(t, float))
        w = 2.0 * np.pi * self.frequency
        ph = w * t + self.phase
        cyc = (np.sin(ph), np.cos(ph), -np.sin(ph), -np.cos(ph))
        out = np.array([self.amplitude * w**k * cyc[k % 4] for k in range(order + 1)])
        out[0] += self.offset
        return out

    def describe(self):
        return (f"sine (reference.amplitude = {self.amplitude:g} rad, "
                f"reference.frequency = {self.frequency:g} Hz)")


class ConstantPath:
    """theta(t) = value: a hold."""

    breaks = ()
    period = None

    def __init__(self, value):
        self.value = float(value)

    def jet(self, t, order=JET_ORDER):
        t = np.atleast_1d(np.asarray(t, float))
        out = np.zeros((order + 1, t.size))
        out[0] = self.value
        return out

    def describe(self):
        return f"hold at {self.value:g} rad"


class PolyPiece:
    """A polynomial on [t0, t0 + T] in Legendre form, u = 2 (t - t0)/T - 1 (continued
    outside; the Legendre form keeps degree-9 transitions well conditioned)."""

    breaks = ()
    period = None

    def __init__(self, t0, T, coef):
        self.t0, self.T = float(t0), float(T)
        self.coef = np.asarray(coef, float)
        self._der = [self.coef]
        for _ in range(JET_ORDER + 2):
            self._der.append(leg.legder(self._der[-1]))

    def jet(self, t, order=JET_ORDER):
        t = np.atleast_1d(np.asarray(t, float))
        u = 2.0 * (t - self.t0) / self.T - 1.0
        g = 2.0 / self.T
        return np.array([leg.legval(u, self._der[k]) * g**k for k in range(order + 1)])

    def describe(self):
        return (f"polynomial of degree {len(self.coef) - 1} on "
                f"[{self.t0:g}, {self.t0 + self.T:g}] s")


class PiecewisePath:
    """Pieces joined at ``breaks``: piece i holds t in [breaks[i-1], breaks[i]).

    ``label`` names the path in messages (the setting that made it).  A path that is
    periodic only after a transition is not a periodic reference (``period`` is None).
    """

    period = None

    def __init__(self, breaks, pieces, label=None):
        self.breaks = tuple(float(b) for b in breaks)
        self.pieces = list(pieces)
        self.label = label
        if len(self.pieces) != len(self.breaks) + 1:
            raise ValueError("a piecewise path needs one piece more than breaks")

    def jet(self, t, order=JET_ORDER):
        t = np.atleast_1d(np.asarray(t, float))
        idx = np.searchsorted(self.breaks, t, side="right")
        out = np.empty((order + 1, t.size))
        for i, piece in enumerate(self.pieces):
            sel = idx == i
            if np.any(sel):
                out[:, sel] = piece.jet(t[sel], order)
        return out

    def describe(self):
        return self.label or " then ".join(p.describe() for p in self.pieces)


class SamplePath:
    """A hub path through samples (t_k, theta_k), from rest to rest: the degree-9
    interpolating spline whose rate, acceleration, jerk and snap vanish at both ends (C^4
    against the holds before and after, as the inverse dynamics needs: the torque holds
    theta^(4) through the gear twist), the end angles held outside.

    The samples must be increasing in time, at least 3, finite; ``label`` names the path in
    messages (e.g. the CSV file it came from)."""

    breaks = ()
    period = None

    def __init__(self, t, theta, label=""):
        t = np.asarray(t, float)
        th = np.asarray(theta, float)
        what = label or "the path"
        if t.ndim != 1 or t.shape != th.shape or t.size < 3:
            raise ConfigError(f"{what}: give at least 3 samples of t and theta, as columns")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(th))):
            raise ConfigError(f"{what}: t and theta must be finite")
        if not np.all(np.diff(t) > 0):
            raise ConfigError(f"{what}: t must increase from sample to sample")
        rest = [(k, 0.0) for k in range(1, JET_ORDER + 1)]
        self.spline = make_interp_spline(t, th, k=2 * JET_ORDER + 1, bc_type=(rest, rest))
        self.t0, self.t1 = float(t[0]), float(t[-1])
        self.label = label
        self.n_samples = t.size

    def jet(self, t, order=JET_ORDER):
        t = np.atleast_1d(np.asarray(t, float))
        tc = np.clip(t, self.t0, self.t1)
        inside = (t >= self.t0) & (t <= self.t1)
        out = np.array([self.spline(tc, nu=k) for k in range(order + 1)])
        out[1:, ~inside] = 0.0
        return out

    def describe(self):
        return self.label or (f"path through {self.n_samples} samples on "
                              f"[{self.t0:g}, {self.t1:g}] s")


class HoldCompensated:
    """theta(t) - Ts^2 theta''(t)/12: the path whose held (hold-averaged) torque puts the
    held plant's hub on theta at the samples, to O(Ts^4).

    With the average torque over each hold, a double integrator's position at the
    samples is theta + Ts^2/12 (theta'' - theta''(0)): the moment of the held minus the
    continuous torque over an interval is + Ts^3 u'/12.  A sine stays a sine (amplitude
    times 1 + (w Ts)^2 / 12) and stays periodic.
    """

    def __init__(self, path, sample_time):
        self.inner = path
        self.Ts = float(sample_time)
        self.breaks = tuple(getattr(path, "breaks", ()))
        self.period = getattr(path, "period", None)

    def jet(self, t, order=JET_ORDER):
        j = self.inner.jet(t, order + 2)
        return j[:order + 1] - self.Ts**2 / 12.0 * j[2:]

    def describe(self):
        return self.inner.describe()


def path_from_reference(ref):
    """A hub path from a flexarm reference (Sine, Quintic) or a path (returned as is)."""
    if hasattr(ref, "jet"):
        return ref
    name = type(ref).__name__
    if name == "Sine":
        return SinePath(ref.amplitude, ref.frequency, ref.phase, ref.offset)
    if name == "Quintic":
        mono = np.polynomial.Polynomial([0, 0, 0, 10.0, -15.0, 6.0])
        lc = leg.poly2leg(mono(np.polynomial.Polynomial([0.5, 0.5])).coef)
        lc = lc * (ref.end - ref.start)
        lc[0] += ref.start
        return PiecewisePath([ref.t0, ref.t0 + ref.duration],
                             [ConstantPath(ref.start), PolyPiece(ref.t0, ref.duration, lc),
                              ConstantPath(ref.end)],
                             label=f"quintic move of {ref.end - ref.start:g} rad "
                                   f"(reference.move_duration = {ref.duration:g} s)")
    raise ConfigError(f"reference.type = {name!r} has no analytic hub path for the "
                      "feedforward; use a sine, a quintic or a planned move")


# --- the beam under a prescribed hub ----------------------------------------------------
@dataclass
class BeamRun:
    """The beam on a grid: times t (m+1,), hub jets (order 3: theta..theta'') on the grid,
    z (m+1, 2n), the hub torque F (m+1,) and ddq (m+1, n)."""

    t: np.ndarray
    hub: np.ndarray
    z: np.ndarray
    F: np.ndarray
    ddq: np.ndarray


class HubDrivenBeam:
    """One model's beam under prescribed hub motion (compiled, :mod:`plan_kernel`)."""

    def __init__(self, model):
        self.model = model
        self.n = model.n_modes
        self.arrays = model.kernel_arrays()
        #: the hub-held beam frequencies (the clamped-mass modes), rad/s
        self.omega_beam = np.asarray(model.modes.omega, float)

    def step_for(self, span: float) -> tuple[int, float]:
        """(steps, h) covering ``span`` s with omega_b h <= OMEGA_H."""
        m = max(1, math.ceil(span * self.omega_beam.max() / OMEGA_H - 1e-9))
        return m, span / m

    def run_jets(self, t, jets, z0) -> BeamRun:
        """Integrate over the grid ``t`` (2m+1 half-step times) with hub jets (>= 3, 2m+1)."""
        m = (t.size - 1) // 2
        h = (t[-1] - t[0]) / m
        path = np.ascontiguousarray(jets[:3].T)
        out_z = np.empty((m + 1, 2 * self.n))
        out_F = np.empty(m + 1)
        out_a = np.empty((m + 1, self.n))
        plan_kernel.beam_under_hub(np.asarray(z0, float), path, h, *self.arrays, out_z,
                                   out_F, out_a)
        return BeamRun(t[::2], jets[:, ::2], out_z, out_F, out_a)

    def run(self, path, t0, t1, z0, steps=None, order=2) -> BeamRun:
        if steps is None:
            steps, _ = self.step_for(t1 - t0)
        t = np.linspace(t0, t1, 2 * steps + 1)
        return self.run_jets(t, path.jet(t, order), z0)


# --- inverse dynamics -------------------------------------------------------------------
@dataclass
class FeedforwardPlan:
    """The feedforward of a hub path for one model, per sample of the controller.

    ``tau`` (N,): the torque table (hold averages); ``tau_point`` (N,): the continuous
    torque at t_k; ``x`` (N, ns): the reference state at t_k; ``dx`` (N, ns): its rate;
    ``t`` (N,): the sample times.  ``evaluate(ts)``: the continuous torque at the RK4
    grid times near ts (for open-loop checks through a fine table).
    """

    model: object
    path: object
    sample_time: float
    t: np.ndarray
    tau: np.ndarray
    tau_point: np.ndarray
    x: np.ndarray
    dx: np.ndarray
    grid_t: np.ndarray
    grid_tau: np.ndarray
    info: dict = field(default_factory=dict)

    def for_controller(self, sensors, model=None, delay: int = 0, note: str = "") -> Feedforward:
        """The tables of :class:`flexarm.control.lti.Feedforward`: the torque, the
        reference state and the reference's own measurement by ``sensors`` (the
        accelerometer from the reference's accelerations).  With a computation ``delay``
        of one sample the torque table is read one sample ahead."""
        model = self.model if model is None else model
        if sensors.ideal:
            z = self.x.copy()
        else:
            z = np.array([sensors.exact(model, x, acc=dx[model.n_modes + 2:])
                          for x, dx in zip(self.x, self.dx, strict=True)])
        tau = self.tau[delay:] if delay else self.tau
        return Feedforward(tau, self.x, z, note or self.info.get("note", ""))

    def torque_tv(self, t_from=None, t_to=None) -> float:
        """Total variation per second of the held torque table over [t_from, t_to)."""
        sel = np.ones(self.t.size, bool)
        if t_from is not None:
            sel &= self.t >= t_from - 1e-12
        if t_to is not None:
            sel &= self.t < t_to - 1e-12
        tau = self.tau[sel]
        span = sel.sum() * self.sample_time
        return float(np.abs(np.diff(tau)).sum() / span) if span > 0 else 0.0


def _check_torque(peak, t_peak, path, limit, margin):
    if limit is None:
        return
    if abs(peak) > limit - margin:
        extra = f" less {margin:g} N m kept for the feedback" if margin else ""
        raise ConfigError(f"reference = {path.describe()} cannot be followed: its "
                          f"feedforward motor torque peaks at {abs(peak):.3g} N m "
                          f"(t = {t_peak:.3g} s), above controller.torque_limit = "
                          f"{limit:g} N m{extra}")


def _derivatives(F, h):
    """(F', F'') on a uniform grid: central differences, one-sided second order at ends."""
    d1 = np.empty_like(F)
    d2 = np.empty_like(F)
    d1[1:-1] = (F[2:] - F[:-2]) / (2 * h)
    d2[1:-1] = (F[2:] - 2 * F[1:-1] + F[:-2]) / h**2
    d1[0] = (-3 * F[0] + 4 * F[1] - F[2]) / (2 * h)
    d1[-1] = (3 * F[-1] - 4 * F[-2] + F[-3]) / (2 * h)
    d2[0] = (2 * F[0] - 5 * F[1] + 4 * F[2] - F[3]) / h**2
    d2[-1] = (2 * F[-1] - 5 * F[-2] + 4 * F[-3] - F[-4]) / h**2
    return d1, d2


def _drive(model, hub, F, h, drive=None):
    """delta and its rates from F, then tau_M, along a grid (module docstring); ``drive``:
    the nominal stiffness curve to invert (None or linear: the model's K)."""
    p = model.params
    N, K, cJ, JM, cM = (p.gear_ratio, p.gear_stiffness, p.joint_damping, p.motor_inertia,
                        p.motor_damping)
    if drive is not None and drive.stiffness_curve != "linear":
        curve = drive.curve_only()
        delta = curve.twist(F, K)
        if cJ:
            # c_J ddelta + T(delta) = F, quasi-statically, as for the linear spring
            delta = curve.twist(F - cJ * _derivatives(delta, h)[0], K)
        ddelta, dddelta = _derivatives(delta, h)
        tau = JM * N * (hub[2] + dddelta) + F / N + cM * N * (hub[1] + ddelta)
        return tau, delta, ddelta, dddelta
    dF, ddF = _derivatives(F, h)
    delta = F / K
    ddelta = dF / K
    dddelta = ddF / K
    if cJ:
        # c_J ddelta + K delta = F, quasi-statically (c_J omega / K << 1)
        d3F = np.gradient(ddF, h)
        d4F = np.gradient(d3F, h)
        delta = (F - cJ * dF / K + cJ**2 * ddF / K**2) / K
        ddelta = (dF - cJ * ddF / K + cJ**2 * d3F / K**2) / K
        dddelta = (ddF - cJ * d3F / K + cJ**2 * d4F / K**2) / K
    tau = JM * N * (hub[2] + dddelta) + F / N + cM * N * (hub[1] + ddelta)
    return tau, delta, ddelta, dddelta


def _substeps(beam: HubDrivenBeam, Ts: float) -> int:
    """RK4 steps per sample: even (Simpson) and omega_b h <= OMEGA_H."""
    m = max(2, math.ceil(Ts * beam.omega_beam.max() / OMEGA_H - 1e-9))
    return m + (m % 2)


def inverse_dynamics(model, path, duration, sample_time=1e-3, z0=None, t0=0.0,
                     torque_limit=TORQUE_LIMIT, margin=0.0, hold_compensation=True,
                     note="", drive=None) -> FeedforwardPlan:
    """Exact inverse dynamics of a prescribed hub path, sampled for a ZOH controller.

    Parameters
    ----------
    model : ArmModel
        The model the feedforward is computed on (the controller's).
    path : hub path or flexarm reference (Sine, Quintic)
    duration : float
        Length of the table, s (whole samples).
    sample_time : float
    z0 : array, optional
        The beam's state (q, dq) at t0 (default: at rest, straight).  For a planned path
        the beam starts at rest; on a periodic orbit, give the orbit's state.
    torque_limit : float or None
        Peak allowed (the rig's 1.91 N m); None disables the check (a one-line
        ConfigError names the reference otherwise).
    margin : float
        Torque kept for the feedback (N m).
    hold_compensation : bool
        Plan the torque for :class:`HoldCompensated` (module docstring).
    drive : flexarm.arm.drive.Drive, optional
        The nominal drive whose stiffness curve the twist follows (module docstring);
        None: the model's linear spring.
    """
    tic = time.perf_counter()
    path = path_from_reference(path)
    Ts = float(sample_time)
    n_samples = round(duration / Ts)
    if n_samples < 1:
        raise ConfigError(f"simulation.duration = {duration} is shorter than one sample")
    beam = HubDrivenBeam(model)
    m = _substeps(beam, Ts)
    steps = n_samples * m
    t = t0 + Ts * np.arange(2 * steps + 1) / (2 * m)
    z0 = np.zeros(2 * beam.n) if z0 is None else np.asarray(z0, float)
    planned = HoldCompensated(path, Ts) if hold_compensation else path
    run = beam.run_jets(t, planned.jet(t, 2), z0)
    h = Ts / m
    tau, delta, ddelta, dddelta = _drive(model, run.hub, run.F, h, drive)
    # Simpson average over each hold interval (m even sub-intervals)
    w = np.ones(m + 1)
    w[1:-1:2], w[2:-1:2] = 4.0, 2.0
    w /= w.sum()
    curved = drive is not None and drive.stiffness_curve != "linear"
    p = model.params
    # a curve's kinks make the twist rate jump, a one-step spike in its second derivative
    # that Simpson's weights (4/3 or 2/3 of a step) would integrate wrongly, and the open
    # loop would drift: that term's hold average is taken exactly, as the rate's change
    # over the sample
    avg = tau - p.motor_inertia * p.gear_ratio * dddelta if curved else tau
    tab = avg[:-1].reshape(n_samples, m)
    table = tab @ w[:-1] + np.append(tab[1:, 0], avg[-1]) * w[-1]
    if curved:
        table += p.motor_inertia * p.gear_ratio * np.diff(ddelta[::m]) / Ts
    # the reference state at the samples, on the path itself
    k = np.arange(n_samples) * m
    hub = path.jet(run.t[k], 2)
    n, nd = beam.n, beam.n + 2
    N = model.params.gear_ratio
    x = np.zeros((n_samples, 2 * nd))
    dx = np.zeros((n_samples, 2 * nd))
    x[:, 1], x[:, nd + 1] = hub[0], hub[1]
    x[:, 0] = N * (hub[0] + delta[k])
    x[:, nd] = N * (hub[1] + ddelta[k])
    x[:, 2:nd], x[:, nd + 2:] = run.z[k, :n], run.z[k, n:]
    dx[:, :nd] = x[:, nd:]
    dx[:, nd], dx[:, nd + 1] = N * (hub[2] + dddelta[k]), hub[2]
    dx[:, nd + 2:] = run.ddq[k]
    i = int(np.argmax(np.abs(tau)))
    _check_torque(tau[i], run.t[i], path, torque_limit, margin)
    info = {"peak_torque_Nm": float(abs(tau[i])), "t_peak_s": float(run.t[i]),
            "hold_compensation": hold_compensation, "substeps": m,
            "stiffness_curve": "linear" if drive is None else drive.stiffness_curve,
            "seconds": time.perf_counter() - tic, "note": note}
    plan = FeedforwardPlan(model, path, Ts, t0 + Ts * np.arange(n_samples), table, tau[k],
                           x, dx, run.t, tau, info)
    info["torque_tv_per_s"] = plan.torque_tv()
    return plan


# --- periodic orbit ---------------------------------------------------------------------
@dataclass
class Orbit:
    """The periodic steady state of the beam under an exactly periodic hub motion.

    ``z0`` at ``t0``; ``monodromy`` the period map's Jacobian; ``multipliers`` its
    eigenvalues (on the unit circle for the undamped arm: the orbit is neutrally stable).
    """

    model: object
    path: object
    t0: float
    period: float
    z0: np.ndarray
    monodromy: np.ndarray
    multipliers: np.ndarray
    residual: float
    iterations: int
    seconds: float

    def state(self, t: float) -> np.ndarray:
        """z on the orbit at time t."""
        T = self.period
        tt = self.t0 + (t - self.t0) % T
        if tt == self.t0:
            return self.z0.copy()
        return HubDrivenBeam(self.model).run(self.path, self.t0, tt, self.z0).z[-1]


def _require_periodic(reference):
    path = path_from_reference(reference)
    T = getattr(path, "period", None)
    if not T:
        kind = type(reference).__name__.lower()
        raise ConfigError(f"reference.type = {kind!r} is not periodic: a periodic orbit "
                          "needs a periodic reference (reference.type = 'sine')")
    return path, float(T)


def _linear_orbit_guess(beam, path, t0):
    """The hub-held linearised beam's periodic response (exact for the linear model):
    q'' + Omega^2 q = -h theta''."""
    if not isinstance(path, SinePath):
        return np.zeros(2 * beam.n)
    w = 2 * np.pi * path.frequency
    ph = w * t0 + path.phase
    g = beam.model.modes.coupling * path.amplitude * w**2 / (beam.omega_beam**2 - w**2)
    return np.concatenate([g * np.sin(ph), g * w * np.cos(ph)])


def _newton(residual, x0, jac_step, tol, max_iter, what, atol=0.0):
    """Newton with a forward-difference Jacobian and step halving; (x, r, its, rel).
    Stops at |r| <= max(tol |r_0|, atol).

    The Jacobian is kept while each step cuts the residual at least fivefold (a chord
    method): the residuals here are nearly linear in the unknowns, and a Jacobian costs
    one integration per unknown.
    """
    x = np.array(x0, float)
    r = residual(x)
    r0 = max(np.linalg.norm(r), 1e-300)
    it = 0
    J = None
    while it < max_iter and np.linalg.norm(r) > max(tol * r0, atol):
        if J is None:
            J = np.empty((r.size, x.size))
            for j in range(x.size):
                xp = x.copy()
                xp[j] += jac_step[j]
                J[:, j] = (residual(xp) - r) / jac_step[j]
        try:
            step = np.linalg.solve(J, -r)
        except np.linalg.LinAlgError:
            raise DesignError(f"{what}: the Newton system is singular (a resonance?)") from None
        it += 1
        lam = 1.0
        while lam >= 1.0 / 64:
            r_try = residual(x + lam * step)
            if np.linalg.norm(r_try) < np.linalg.norm(r):
                break
            lam *= 0.5
        else:
            if it > 1:
                J = None   # a stale Jacobian may be why: try once with a fresh one
                continue
            break          # stagnation at the integration noise, or no solution
        if np.linalg.norm(r_try) > 0.2 * np.linalg.norm(r):
            J = None
        x, r = x + lam * step, r_try
    return x, r, it, float(np.linalg.norm(r) / r0)


def periodic_orbit(model, reference, t0=0.0, tol=1e-12, max_iter=20) -> Orbit:
    """The beam's periodic steady state under the exact periodic hub motion ``reference``.

    A non-periodic reference is refused with a one-line ConfigError; a resonance, where
    Newton finds no orbit, raises DesignError.
    """
    tic = time.perf_counter()
    path, T = _require_periodic(reference)
    beam = HubDrivenBeam(model)
    steps, _ = beam.step_for(T)
    t = np.linspace(t0, t0 + T, 2 * steps + 1)
    jets = path.jet(t, 2)

    def G(z):
        return beam.run_jets(t, jets, z).z[-1] - z

    z_guess = _linear_orbit_guess(beam, path, t0)
    scale = np.maximum(np.abs(z_guess), 1e-3 * max(np.abs(z_guess).max(), 1e-6))
    # stop at the integration's own precision: a near-linear orbit's first residual is
    # already small, and iterating on below 1e-11 of the orbit only chases rounding
    z, r, it, rel = _newton(G, z_guess, 1e-7 * scale, tol, max_iter, "periodic orbit",
                            atol=1e-11 * max(np.linalg.norm(z_guess), 1e-12))
    if rel > 1e-8 and np.linalg.norm(r) > 1e-10 * max(np.linalg.norm(z), 1e-12):
        raise DesignError(f"no periodic orbit of the beam under the {path.describe()} "
                          f"(tip mass {model.params.tip_mass:g} kg): Newton stops at "
                          f"{rel:.2g} of its first residual (a resonance of the undamped "
                          "arm?)")
    mono = np.empty((z.size, z.size))
    for j in range(z.size):
        e = np.zeros(z.size)
        e[j] = 1e-7 * scale[j]
        mono[:, j] = (G(z + e) - G(z - e)) / (2 * e[j])
    mono += np.eye(z.size)
    return Orbit(model, path, t0, T, z, mono, np.linalg.eigvals(mono),
                 float(np.linalg.norm(r)), it, time.perf_counter() - tic)
