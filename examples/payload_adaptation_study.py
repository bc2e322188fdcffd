"""Issue 23's adaptation, measured before it is built into the controller.

    python examples/payload_adaptation_study.py [exact] [sensitivity] [interpolation]
                                                [gap] [damping] [model_errors]
                                                [--json FILE]

``rig_sine``'s servo design for 0.2 kg (n = 2, elastica, the rig's sensors with noise and
quantisation, seed 0, E(t) = 20 sin t), run for 6 s on plants of other payloads; hub error
and tip vibration about the plant's own orbit over [4, 6] s (issue 23's window).

The question each case answers (docs/rig.md, "Adapting to the payload: what was measured"):

* ``exact``: the feedforward switched at t_a = 0.5 s onto a plan for the *true* payload
  (the planned transition from that payload's beam, under the nominal start, onto its
  own periodic orbit by t_b = 1.5 s): the best a switched feedforward can do;
* ``sensitivity``: the same plan for a payload 0.1-0.3 g off: what an estimate's error
  costs;
* ``interpolation``: plans of neighbouring payloads interpolated (linear at 2.5 g,
  cubic at 12.5 g, linear at 12.5 g) against the exact plan;
* ``gap``: the payloads near the 3:1 internal resonance that have no periodic orbit;
* ``model_errors``: the built-in adaptation (``RigRules(identify_payload=True,
  adapt_payload=True)``) and the nominal design on plants whose gear or beam is off the
  controller's model;
* ``damping``: a study feedback that damps what the switch leaves, through the hub: the
  joint reference shifted by a band-pass of the root strain's change over one period
  (``Comb``; the change of a periodic orbit over a period is zero, so only the free
  vibration drives it).

The switch and the damping are wrappers around the controller's ``step(t, z)`` (shifting
the readings by the reference's change and adding the torque's), study pieces, not
controller options.
"""

from __future__ import annotations

import json
import math
import sys

import numpy as np
import scipy.signal

import flexarm as fa
from flexarm.arm import SensorSet
from flexarm.control import feedforward as ff
from flexarm.control import transition as tr
from flexarm.control.rig import RigRules, RigTask, clamped_frequencies, rig_plan_path
from flexarm.sim.closed_loop_plan import rig_controller
from flexarm.sim.metrics import run_metrics

MODEL = fa.ArmModel(fa.TABLE_I, 2)
SENSORS = SensorSet.rig()
E = fa.Disturbance(20.0, 1.0, entry="acceleration")
TASK = RigTask.sine(2.0, 1.0, 6.0)
TS = 1e-3
#: the switch and the landing (s): the estimate is within 0.2 % by 0.25 s
T_A, T_B = 0.5, 1.5


def _controller():
    return rig_controller(MODEL, SENSORS, TASK, RigRules(), "servo")[0]


def member_tables(ctrl, m, ta=T_A, tb=T_B):
    """(d tau, d z_ref): the change of the torque table and of the reference's
    measurement that moves the feedforward, from sample ta / Ts on, onto the plan of
    payload m: its beam's state at ta under the nominal start, a transition onto its own
    periodic orbit by tb, the exact inverse dynamics after."""
    path = rig_plan_path(MODEL, TASK, RigRules().for_model(MODEL))
    sine = ff.path_from_reference(TASK.sine_reference)
    tau0, zref0 = ctrl._tff[:, 0], ctrl._zref
    rows = tau0.size
    mi = MODEL.with_params(tip_mass=m)
    ka = round(ta / TS)
    nd = mi.n_modes + 2
    xa = ff.inverse_dynamics(mi, path, ta + TS, TS, torque_limit=None).x[ka]
    za = np.concatenate([xa[2:nd], xa[nd + 2:]])
    orbit = ff.periodic_orbit(mi, sine)
    plan = tr.plan_transition([mi], path, sine, ta, tb, [orbit.state(tb)],
                              f"onto the orbit of {m:g} kg", starts=[za])
    margin = MODEL.slow_inertia * 20.0 / MODEL.params.gear_ratio
    tab = ff.inverse_dynamics(mi, plan.path, (rows - ka) * TS, TS, z0=za, t0=ta,
                              torque_limit=1.91, margin=margin)
    dtau, dz = np.zeros(rows), np.zeros_like(zref0)
    dtau[ka:] = tab.tau - tau0[ka:]
    dz[ka:] = tab.for_controller(SENSORS, mi).z - zref0[ka:]
    return dtau, dz


class Switched:
    """The controller with its tables changed by (d tau, d z_ref) (past their end, their
    last period repeated, as the controller's own)."""

    def __init__(self, inner, dtau, dz, period=1000):
        self.inner, self.dtau, self.dz, self.period = inner, dtau, dz, period
        self.sample_time, self.measurement = inner.sample_time, inner.measurement
        self.reset()

    def __getattr__(self, key):
        return getattr(self.inner, key)

    def reset(self):
        self.inner.reset()
        self.k = 0

    def step(self, t, z):
        n, k = self.dtau.size, self.k
        self.k += 1
        kk = k if k < n else n - self.period + (k - n) % self.period
        return self.inner.step(t, np.asarray(z, float) - self.dz[kk]) + self.dtau[kk]


class Comb:
    """The study damping: the joint reference shifted by rho = g (cos(phi) y +
    sin(phi) y' / w), y the unit band-pass (damping 0.3, centre w) of the root strain's
    change over one period, from t_on."""

    def __init__(self, inner, w, g, phi, t_on, period=1000, zeta=0.3):
        self.inner, self.w, self.g, self.phi, self.t_on = inner, w, g, phi, t_on
        self.period, self.zeta = period, zeta
        self.sample_time, self.measurement = inner.sample_time, inner.measurement
        A = np.array([[0.0, 1.0], [-w * w, -2 * zeta * w]])
        B = np.array([[0.0], [2 * zeta * w]])
        d = scipy.signal.cont2discrete((A, B, np.eye(2), np.zeros((2, 1))), TS, "bilinear")
        self.Ad, self.Bd = d[0], d[1][:, 0]
        self.reset()

    def __getattr__(self, key):
        return getattr(self.inner, key)

    def reset(self):
        self.inner.reset()
        self.buf, self.k, self.x, self.peak = np.zeros(self.period), 0, np.zeros(2), 0.0

    def step(self, t, z):
        z = np.array(z, float)
        i = self.k % self.period
        d = z[2] - self.buf[i] if t >= self.t_on - 1e-9 else 0.0
        self.buf[i] = z[2]
        self.k += 1
        y = self.x[1]
        dy = (-self.w**2 * self.x[0] - 2 * self.zeta * self.w * y) / self.w
        rho = self.g * (math.cos(self.phi) * y + math.sin(self.phi) * dy)
        self.peak = max(self.peak, abs(rho))
        self.x = self.Ad @ self.x + self.Bd * d
        z[1] -= rho
        return self.inner.step(t, z)


def run(ctrl, plant_mass):
    res = fa.simulate(fa.FlexiblePlant(MODEL.with_params(tip_mass=plant_mass)), ctrl, 6.0, E)
    met = run_metrics(res, 4.0, ctrl.reference, with_tip_vibration=True)
    return {"status": res.status, "max_abs_error_deg": met.get("max_abs_error_deg"),
            "tip_vibration_mm": met.get("tip_vibration_mm")}


def main(argv):
    out = {}
    cases = [a for a in argv if not a.startswith("--")] or [
        "exact", "sensitivity", "interpolation", "gap", "damping", "model_errors"]
    ctrl = _controller()

    def show(label, row):
        out[label] = row
        print(label, row, flush=True)

    if "exact" in cases:
        for m in (0.15, 0.175, 0.225, 0.25):
            show(f"exact {m:g} kg", run(Switched(ctrl, *member_tables(ctrl, m)), m))
    if "sensitivity" in cases:
        for m, dm in ((0.15, 0.0003), (0.25, -0.0001)):
            show(f"plan {m + dm:g} kg on {m:g} kg",
                 run(Switched(ctrl, *member_tables(ctrl, m + dm)), m))
    if "interpolation" in cases:
        for m, ms in ((0.15125, (0.15, 0.1525)), (0.15625, (0.15, 0.1625)),
                      (0.15625, (0.1375, 0.15, 0.1625, 0.175))):
            tabs = [member_tables(ctrl, mi) for mi in ms]
            lag = [math.prod((m - ms[j]) / (ms[i] - ms[j]) for j in range(len(ms)) if j != i)
                   for i in range(len(ms))]
            dtau = sum(w * t[0] for w, t in zip(lag, tabs, strict=True))
            dz = sum(w * t[1] for w, t in zip(lag, tabs, strict=True))
            show(f"{m:g} kg from {ms}", run(Switched(ctrl, dtau, dz), m))
    if "gap" in cases:
        sine = ff.path_from_reference(TASK.sine_reference)
        none = []
        for m in np.round(np.arange(0.236, 0.2525, 0.001), 4):
            try:
                ff.periodic_orbit(MODEL.with_params(tip_mass=float(m)), sine)
            except fa.DesignError:
                none.append(float(m))
        show("no periodic orbit at (kg)", none)
    if "damping" in cases:
        for m, mh, g in ((0.15, 0.2, 3.0), (0.25, 0.2499, 1.0), (0.25, 0.2499, 3.0)):
            w = float(clamped_frequencies(MODEL.with_params(tip_mass=mh))[0])
            inner = ctrl if mh == 0.2 else Switched(ctrl, *member_tables(ctrl, mh))
            t_on = 2.0 if mh == 0.2 else T_B + 1.0
            c = Comb(inner, w, g, math.radians(270.0), t_on)
            row = run(c, m)
            row["peak_shift_rad"] = c.peak
            show(f"damping g = {g:g} on {m:g} kg, tables of {mh:g} kg", row)
    if "model_errors" in cases:
        adaptive = rig_controller(MODEL, SENSORS, TASK,
                                  RigRules(identify_payload=True, adapt_payload=True),
                                  "servo")[0]
        P = fa.TABLE_I
        for key, factor in (("gear_stiffness", 1.1), ("bending_stiffness", 1.01)):
            ch = {key: factor * getattr(P, key)}
            for m in (0.2, 0.25):
                for label, c in (("adapted", adaptive), ("nominal", ctrl)):
                    plant = fa.ArmModel(P.replace(tip_mass=m, **ch), 2)
                    res = fa.simulate(fa.FlexiblePlant(plant), c, 6.0, E)
                    met = run_metrics(res, 4.0, c.reference, with_tip_vibration=True)
                    ad = res.info.get("payload", {}).get("adaptation", {})
                    show(f"{label} {key} x{factor:g} {m:g} kg",
                         {"max_abs_error_deg": met.get("max_abs_error_deg"),
                          "tip_vibration_mm": met.get("tip_vibration_mm"),
                          "estimate_kg": ad.get("estimate_kg")})
    if "--json" in argv:
        with open(argv[argv.index("--json") + 1], "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main(sys.argv[1:])
