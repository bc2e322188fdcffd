"""Issue 22's move on friction: the stop planned as impulsive steps of the stuck motor, as
it was measured before it was built into the controller (the compiled block now runs it:
``flexarm.control.friction_stop``; this study turns that off and wraps ``step()``).

    python examples/friction_stop_study.py [--json FILE]

``rig_rest_to_rest``'s LQG told ``friction_max = 0.03`` N m (n = 2, elastica, the rig's
sensors with noise and quantisation, seed 0, E(t) = 20 sin t), on LuGre motor friction
F_c (static 1.5 F_c, Stribeck 1 rad/s); hub error and residual tip over [1.5, 3.5] s,
issue 22's window.  The shipped design stops the motor 0.004-0.006 deg short, inside the
loop's friction dead band, and the stuck motor cannot damp the beam (docs/rig.md, "The
move on friction").  This study stops it where it should stop, with the rig's sensors:

* **An observer of the chain beyond the motor** (:class:`LockedChain`).  Given the motor
  angle, the link (hub on the gear spring, and the beam) is a linear chain whose input is
  theta_M itself: its modes are the motor-locked ones (19.7, 197 and 5228 rad/s for
  Table I).  A Kalman filter of that chain, its input the motor encoder's reading
  (first-order hold between samples: a held input kicks the hub's 5228 rad/s mode at
  every count), its outputs the joint encoder, the root strain and the tip
  accelerometer, runs from the plan's rest on.  It needs no friction model: the
  friction acts on the motor, whose angle it reads.
* **Steps of the motor, planned to cancel the chain's modes** (:class:`ImpulsiveStop`).
  A quick step of theta_M / N by delta shifts the chain's rest by delta, so mode i's
  phasor moves by -delta p_i (p_i = Phi_i^T M e_J).  A round of 7 steps, 25 ms apart
  (about half the first mode's period: a posicast in effect, spread; away from multiples
  of half the second mode's period, where the steps' columns for that mode collapse),
  is the least-norm solution that lands the hub on the target and leaves the first two
  modes at rest.  It is re-solved after each step with the steps measured by the motor
  encoder, from the round's first estimate; a round starts only if it ends before the
  settle time, so nothing moves the motor inside the residual window.
* **A step is one sample's torque pulse** on top of the holding torque.  On Coulomb
  friction F a pulse P for one sample h moves the motor by d = (P - F) P h^2 / (2 J_M F),
  so P = F / 2 + sqrt(F^2 / 4 + 2 J_M F d / h^2).  F starts at the fit's level, and each
  step's measured d updates it (one per direction: the bristles' preload differs).
* **The holding torque** between pulses, once the stop has begun, is the friction
  estimator's model of the told disturbance class, a sin wt + b cos wt: the loop's
  feedback is bypassed, since a stuck motor's feedback only winds up.

It is a wrapper around the controller's ``step(t, z)``, a study piece. The built-in stop
differs in its rules (docs/rig.md, "The planned stop"): the spacing by the round's
pseudo-inverse norm, the observer's waits from the settle time, a state for the hub's
offset from the motor's rest in the observer, the hold with the table's torque, and the
block's observer told the pulses.
"""

from __future__ import annotations

import json
import sys

import numpy as np

import flexarm as fa
from flexarm.arm import SensorSet
from flexarm.arm.drive import Drive
from flexarm.arm.linear import statespace
from flexarm.control import kernel as ck
from flexarm.control.friction import TORQUE_NOISE
from flexarm.control.friction_stop import stop_design
from flexarm.control.rig import RigRules, RigTask
from flexarm.sim.closed_loop_plan import rig_controller
from flexarm.sim.metrics import run_metrics

MODEL = fa.ArmModel(fa.TABLE_I, 2)
SENSORS = SensorSet.rig()
E = fa.Disturbance(20.0, 1.0, entry="acceleration")
TASK = RigTask.rest_to_rest(0.0, 1.0, 0.0, 1.0, 3.5)
TS = 1e-3
#: samples the motor encoder must read the same count for a step to have ended
STILL = 3
#: the modes a round cancels (the hub's own mode on the gear, 5228 rad/s, is left alone:
#: a step lasts 2-5 ms, slow for it)
CANCELLED = 2


class LockedChain:
    """The link's chain with the motor angle as its input: modes, and a Kalman filter of
    the joint encoder, the root strain and the tip accelerometer (module docstring)."""

    def __init__(self, model, sensors, ts):
        # the matrices are the built-in stop's (flexarm.control.friction_stop)
        d = stop_design(model, sensors, ts, 1.0)
        self.N = d.gear_ratio
        self.W, self.p, self.m = d.frequencies, d.shift, d.frequencies.size
        self.to_modal = d.to_modal
        # (the study's observer has no state for the hub's offset: the chain's part)
        n = 2 * self.m
        self.Ad, self.B0, self.B1 = d.Ad[:n, :n], d.B0[:n], d.B1[:n]
        self.C, self.D = d.C[:, :n], d.D
        self.R, self.Q, self.P0 = np.diag(d.R), d.Q[:n, :n], np.diag(d.P0[:n])
        nd = model.n_modes + 2
        # tip deflection per unit modal coordinate
        self.tip = np.asarray(statespace(model).C)[2, 1:nd] @ np.linalg.inv(d.to_modal)

    def start(self, z):
        m = self.m
        self.x = np.zeros(2 * m)
        self.x[0] = z[0] / self.N
        self.P = self.P0.copy()
        self.theta_m = z[0]

    def update(self, z):
        """One sample: predict over the last sample with theta_M ramped between its two
        readings, then correct with the three link channels."""
        self.x = self.Ad @ self.x + self.B0 * self.theta_m + self.B1 * z[0]
        self.P = self.Ad @ self.P @ self.Ad.T + self.Q
        self.theta_m = z[0]
        y = np.asarray(z[1:4], float)
        S = self.C @ self.P @ self.C.T + self.R
        G = self.P @ self.C.T @ np.linalg.inv(S)
        self.x = self.x + G @ (y - self.C @ self.x - self.D * z[0])
        self.P = (np.eye(2 * self.m) - G @ self.C) @ self.P

    def modal(self):
        """Each mode's displacement about the rest the motor sets, and its velocity over
        its frequency (the phasor's two parts)."""
        y = self.x[:self.m].copy()
        y[0] -= self.theta_m / self.N
        return self.to_modal @ y, self.to_modal @ self.x[self.m:] / self.W

    def tip_amplitude(self):
        a, b = self.modal()
        return float(np.abs(self.tip[:CANCELLED]) @ np.hypot(a, b)[:CANCELLED])


class ImpulsiveStop:
    """The rig controller with the stop planned as impulsive motor steps (module
    docstring): a wrapper around its ``step(t, z)``."""

    def __init__(self, inner, model, sensors, target, move_end, settle_time,
                 friction_max=0.03, spacing=0.025, steps=7, wait=0.05, rounds=3):
        self.inner = inner
        self.chain = LockedChain(model, sensors, inner.sample_time)
        self.J = model.params.motor_inertia
        self.target, self.t_on, self.deadline = target, move_end, move_end + settle_time
        self.spacing, self.steps, self.wait, self.rounds = spacing, steps, wait, rounds
        self.sample_time = inner.sample_time
        self.reference = inner.reference
        self.omega_e = RigRules().e_frequency
        self.trust = TORQUE_NOISE * friction_max

    def reset(self):
        self.inner.reset()
        self.on = False
        self.hold = None
        self.round = 0
        self.times = []
        self.pending = None
        self.next_t = 0.0
        self.level = None
        self.log = []

    def _holding(self, t):
        a, b = self.hold
        return a * np.sin(self.omega_e * t) + b * np.cos(self.omega_e * t)

    def step(self, t, z):
        tau = self.inner.step(t, z)
        if t < self.t_on - 1e-9 or self.inner.friction_estimate <= self.trust:
            # the stuck-motor rule's threshold: a level the fit cannot tell from zero
            return tau
        if not self.on:
            self.chain.start(z)
            self.on = True
            return tau
        self.chain.update(z)
        if self.hold is not None:
            tau = self._holding(t)
        if self.pending is not None:
            self._pending(t, z)
            return tau
        if t < self.t_on + self.wait - 1e-9 or t < self.next_t - 1e-9:
            return tau
        if not self.times and not self._new_round(t):
            return tau
        if t < self.times[0] - 1e-9:
            return tau
        d = self._next_step(t) * self.chain.N           # motor rad
        if abs(d) < 1e-6 * self.chain.N:
            self.done.append((t, 0.0))
            return tau
        if self.hold is None:
            # from the first pulse on, the holding torque is the fitted disturbance model
            st = self.inner._st
            self.hold = (st[ck.ST_FTH + 1], st[ck.ST_FTH + 2])
            self.level = [self.inner.friction_estimate] * 2
            tau = self._holding(t)
        F = self.level[0 if d > 0 else 1]
        pulse = np.sign(d) * (F / 2 + np.sqrt(F**2 / 4 + 2 * self.J * F * abs(d) / TS**2))
        self.pending = [t, d, pulse, z[0], 0, z[0]]
        return tau + pulse

    def _new_round(self, t):
        if self.round >= self.rounds or t + self.spacing * self.steps > self.deadline:
            return False
        a, b = self.chain.modal()
        hub = abs(self.target - self.chain.theta_m / self.chain.N)
        self.log.append({"t": t, "tip_mm": 1e3 * self.chain.tip_amplitude(),
                         "hub_deg": float(np.degrees(hub))})
        self.round += 1
        self.t0, self.a0, self.b0 = t, a.copy(), b.copy()
        self.u0 = self.chain.theta_m / self.chain.N
        self.times = list(t + self.spacing * np.arange(self.steps))
        self.done = []
        return True

    def _next_step(self, t):
        """The round's least-norm steps (joint rad) at its remaining times, from its first
        estimate and the steps made so far; the first of them."""
        W, p = self.chain.W, self.chain.p
        a, b, total = self.a0.copy(), self.b0.copy(), self.u0
        for tk, dk in self.done:
            a -= dk * p * np.cos(W * (tk - self.t0))
            b -= dk * p * np.sin(W * (tk - self.t0))
            total += dk
        tr = np.array(self.times) - self.t0
        rows, rhs = [np.ones(tr.size)], [self.target - total]
        for i in range(CANCELLED):
            rows += [p[i] * np.cos(W[i] * tr), p[i] * np.sin(W[i] * tr)]
            rhs += [a[i], b[i]]
        steps = np.linalg.pinv(np.array(rows)) @ np.array(rhs)
        self.times.pop(0)
        if not self.times:
            self.next_t = t + self.wait
        return float(steps[0])

    def _pending(self, t, z):
        """A step in progress: it has ended when the encoder has held its count for STILL
        samples; its displacement updates that direction's friction level."""
        t_p, d_req, pulse, z_last, still, _ = self.pending
        still = still + 1 if z[0] == z_last else 0
        self.pending[3:5] = [z[0], still]
        if still < STILL:
            return
        d = z[0] - self.pending[5]
        self.pending = None
        j = 0 if d_req > 0 else 1
        if abs(d) > 0.03 * abs(d_req) and np.sign(d) == np.sign(d_req):
            F_obs = pulse**2 * TS**2 / (2 * self.J * abs(d) + abs(pulse) * TS**2)
            self.level[j] = float(np.sqrt(self.level[j] * F_obs))
        # the step acted about 1.5 samples after its pulse began (the slide's middle)
        self.done.append((t_p + 1.5 * TS, d / self.chain.N))


def _controller():
    """rig_rest_to_rest's LQG told friction_max = 0.03 N m, its built-in stop off."""
    ctrl, _ = rig_controller(MODEL, SENSORS, TASK, RigRules(friction_max=0.03), "lqg")
    ctrl.configure_stop(None)
    return ctrl


def run(fc, stop=True, duration=3.5, n_plant=2, ctrl=None):
    """One run on motor friction fc (N m), with the study's stop or without any."""
    if ctrl is None:
        ctrl = _controller()
    drive = Drive(coulomb_friction=fc, static_ratio=1.5) if fc else Drive()
    plant = fa.FlexiblePlant(fa.ArmModel(fa.TABLE_I, n_plant), drive)
    c = ImpulsiveStop(ctrl, MODEL, SENSORS, 1.0, 1.0, 0.5) if stop else ctrl
    res = fa.simulate(plant, c, duration, E, sensor=SENSORS)
    m = run_metrics(res, 1.0, ctrl.reference)
    tail = None
    if duration >= 1.5 + 2 * 4.0:
        # a long hold: its last 4 s, for hunting or a limit cycle
        w = res.t >= duration - 4.0
        tail = {"hub_deg": float(np.degrees(np.abs(res.error[w])).max()),
                "tip_mm": float(1e3 * np.abs(res.u_tip[w]).max())}
    return {"coulomb_friction": fc, "stop": stop, "n_plant": n_plant, "duration": duration,
            "hub_error_deg": m["hub_error_deg"], "residual_tip_mm": m["residual_tip_mm"],
            "last_4s": tail, "rounds": getattr(c, "log", None),
            "levels": getattr(c, "level", None)}


def main(argv):
    ctrl = _controller()
    rows = []
    cases = [(0.0, True, 3.5, 2), (0.01, False, 3.5, 2)]
    cases += [(fc, True, 3.5, 2) for fc in (0.01, 0.02, 0.03)]
    cases += [(fc, True, 3.5, 4) for fc in (0.01, 0.03)]
    cases += [(fc, True, 21.5, 2) for fc in (0.01, 0.03)]
    for fc, stop, T, n in cases:
        r = run(fc, stop, T, n, ctrl)
        rows.append(r)
        tail = r["last_4s"]
        print(f"F_c {fc:.2f} N m, n = {n}, {'stop' if stop else 'no stop'}, {T:g} s: "
              f"hub {r['hub_error_deg']:.5f} deg, residual {r['residual_tip_mm']:.4f} mm"
              + (f"; last 4 s: hub {tail['hub_deg']:.5f} deg, tip {tail['tip_mm']:.4f} mm"
                 if tail else ""), flush=True)
    if "--json" in argv:
        with open(argv[argv.index("--json") + 1], "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main(sys.argv[1:])
