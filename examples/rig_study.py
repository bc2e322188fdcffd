"""The rig controller against every target of issue 12 (the numbers of docs/rig.md).

    python examples/rig_study.py [sine] [sine_servo] [r2r] [hold] [linear] [compare]
                                  [variants] [undamped] [servo] [plug_in]
                                  [--json FILE]

Default plant "elastica", rig sensors at default resolution and noise (seed 0),
E(t) = 20 sin t (acceleration entry), |tau| <= 1.91 N m, Ts = 1 ms; the controller is
always designed on the nominal n = 2 model, and only the plant changes.  Prints one line
per case; ``--json`` writes them all.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np

import flexarm as fa
from flexarm.arm import SensorSet
from flexarm.control import analysis
from flexarm.control.rig import RigRules, RigTask, design_rig
from flexarm.sim.closed_loop_plan import rig_controller
from flexarm.sim.metrics import run_metrics

P = fa.TABLE_I
DESIGN = fa.ArmModel(P, 2)
DESIGN_TS = 1e-3
E = fa.Disturbance(20.0, 1.0, entry="acceleration")
SENSORS = SensorSet.rig()
K = P.gear_stiffness

SINE_CASES = [("n2", 2, {}), ("n4", 4, {}), ("n2 m0.15", 2, {"tip_mass": 0.15}),
              ("n2 m0.25", 2, {"tip_mass": 0.25}), ("n4 m0.15", 4, {"tip_mass": 0.15}),
              ("n4 m0.25", 4, {"tip_mass": 0.25}),
              ("n2 K x0.7", 2, {"gear_stiffness": 0.7 * K}),
              ("n2 K x1.5", 2, {"gear_stiffness": 1.5 * K})]
R2R_CASES = [("n2 m0.15", 2, {"tip_mass": 0.15}), ("n2 m0.2", 2, {}),
             ("n2 m0.25", 2, {"tip_mass": 0.25}), ("n4 m0.15", 4, {"tip_mass": 0.15}),
             ("n4 m0.2", 4, {}), ("n4 m0.25", 4, {"tip_mass": 0.25}),
             ("n2 K x0.7", 2, {"gear_stiffness": 0.7 * K}),
             ("n2 K x1.5", 2, {"gear_stiffness": 1.5 * K}),
             ("n2 m0.175", 2, {"tip_mass": 0.175}), ("n2 m0.225", 2, {"tip_mass": 0.225})]


def plant(n, **changes):
    return fa.FlexiblePlant(fa.ArmModel(P.replace(**changes), n))


def alternation(tau, window=100):
    """Largest sample-rate (Nyquist) component of the torque over windows of 100 samples,
    N m, on the detrended torque h_k = tau_k - (tau_k-1 + tau_k+1)/2."""
    h = tau[1:-1] - 0.5 * (tau[:-2] + tau[2:])
    nwin = h.size // window
    if nwin == 0:
        return 0.0
    t = h[:nwin * window].reshape(nwin, window)
    return float(np.max(np.abs(t @ (-1.0) ** np.arange(window)) / (2 * window)))


def run(ctrl, pl, duration, tip_vibration=False, disturbance=E):
    tic = time.perf_counter()
    res = fa.simulate(pl, ctrl, duration, disturbance)
    m = run_metrics(res, 1.0, ctrl.reference, with_tip_vibration=tip_vibration)
    tau = res.tau[:-1]
    keep = ("status", "max_abs_error_deg", "tip_vibration_mm", "residual_tip_mm",
            "hub_error_deg", "max_abs_torque_Nm", "torque_tv_per_s")
    out = {k: m.get(k) for k in keep}
    out["alternation_Nm"] = alternation(tau[res.t[:-1] >= 1.0]) if res.success else None
    out["wall_s"] = time.perf_counter() - tic
    return out, res


def fmt(d):
    return {k: (f"{v:.4g}" if isinstance(v, float) else v) for k, v in d.items()}


def sine(rules=None, feedback="lqg", cases=SINE_CASES, duration=5.0):
    rules = RigRules() if rules is None else rules
    task = RigTask.sine(duration=duration)
    ctrl, info = design_rig(DESIGN, SENSORS, task, rules, feedback)
    out = {"design": info}
    for label, n, ch in cases:
        out[label], _ = run(ctrl, plant(n, **ch), duration, tip_vibration=True)
        print(f"sine {feedback} {label:10s}", fmt(out[label]), flush=True)
    return out


def rest_to_rest(rules=None, feedback="lqg", cases=R2R_CASES, duration=3.5,
                 plan="closed_loop"):
    rules = RigRules() if rules is None else rules
    ctrl, info = rig_controller(DESIGN, SENSORS, RigTask.rest_to_rest(duration=duration),
                                rules, feedback, plan)
    out = {"design": info}
    for label, n, ch in cases:
        out[label], _ = run(ctrl, plant(n, **ch), duration)
        print(f"r2r  {feedback} {label:10s}", fmt(out[label]), flush=True)
    return out


def hold(rules=None, masses=(0.2,)):
    """n = 8, modal damping 0.001: the move, then 20 s of hold, per 2 s block."""
    rules = RigRules() if rules is None else rules
    duration = 21.5
    ctrl, _ = rig_controller(DESIGN, SENSORS, RigTask.rest_to_rest(duration=duration), rules)
    out = {}
    for mass in masses:
        pl = plant(8, modal_damping=0.001, tip_mass=mass)
        _, res = run(ctrl, pl, duration)
        t, e, tau = res.t[:-1], np.degrees(res.error[:-1]), res.tau[:-1]
        blocks = []
        for b0 in np.arange(1.5, duration - 1e-9, 2.0):
            w = (t >= b0) & (t < b0 + 2.0)
            blocks.append({"t0": float(b0), "hub_error_deg": float(np.abs(e[w]).max()),
                           "tip_mm": float(1e3 * np.abs(res.u_tip[:-1][w]).max()),
                           "tv_per_s": float(np.abs(np.diff(tau[w])).sum() / 2.0),
                           "alternation_Nm": alternation(tau[w])})
        out[f"m{mass}"] = blocks
        for b in blocks:
            print(f"hold m{mass} t0 {b['t0']:5.1f}", fmt(b), flush=True)
    return out


def linear(rules=None):
    """Spectral radius on n = 2, 4, 8 plants (modal damping 0.001 and 0), spillover."""
    rules = RigRules() if rules is None else rules
    out = {}
    for kind, task in (("sine", RigTask.sine()), ("r2r", RigTask.rest_to_rest())):
        ctrl, _ = rig_controller(DESIGN, SENSORS, task, rules)
        for n in (2, 4, 8):
            for zeta in (0.001, 0.0):
                for mass in (0.15, 0.2, 0.25):
                    pm = fa.ArmModel(P.replace(modal_damping=zeta, tip_mass=mass), n)
                    _, z, _ = analysis.measured_closed_loop(ctrl, pm)
                    out[f"{kind} n{n} zeta{zeta} m{mass}"] = float(np.abs(z).max())
        pm = fa.ArmModel(P.replace(modal_damping=0.001), 8)
        out[f"{kind} spillover n8"] = analysis.spillover(ctrl, pm)
        w = np.array([20.0, np.pi / ctrl.sample_time * 0.999])
        g = analysis.controller_response(ctrl, w)
        out[f"{kind} channel gain 20 rad/s, Nyquist"] = dict(zip(
            SENSORS.labels(), [list(map(float, g[:, j])) for j in range(g.shape[1])],
            strict=True))
        out[f"{kind} noise budget"] = analysis.noise_budget(ctrl, DESIGN)
        out[f"{kind} E response (hub rad, tip m)"] = analysis.disturbance_response(
            ctrl, DESIGN, DESIGN.slow_inertia * 20.0 / P.gear_ratio)
    for k, v in out.items():
        print(k, v if not isinstance(v, float) else f"{v:.6f}", flush=True)
    return out


def _on_tables(blocks, lqg, name):
    """A controller of ``blocks`` on the LQG design's own feedforward tables."""
    from flexarm.control.lqg import RigController

    return RigController(DESIGN, blocks, lqg.sample_time, SENSORS, lqg.feedforward,
                         lqg.torque_limit, lqg.reference, name=name)


def _slowest(blocks, pm, k=2):
    """(radius, the k slowest poles as (decay 1/s, rad/s)) of the sampled loop on pm."""
    _, z, _ = analysis.block_closed_loop(blocks, DESIGN_TS, SENSORS, pm)
    s = np.log(z.astype(complex)) / DESIGN_TS
    s = s[s.imag >= 0]                   # one pole of each conjugate pair
    worst = np.argsort(-s.real)[:k]
    return float(np.abs(z).max()), [(float(-s[i].real), float(s[i].imag)) for i in worst]


def _loop_table(blocks, label, out, ns=(2, 4, 8), masses=(0.15, 0.2, 0.25)):
    for n in ns:
        for mass in masses:
            pm = fa.ArmModel(P.replace(modal_damping=0.001, tip_mass=mass), n)
            radius, slow = _slowest(blocks, pm)
            out[f"radius n{n} m{mass}"], out[f"slowest n{n} m{mass}"] = radius, slow
            print(f"{label} n{n} m{mass} radius {radius:.7f} slowest (decay /s, rad/s) "
                  f"{[(round(a, 4), round(b, 1)) for a, b in slow]}", flush=True)


def _windows(res, width=1.0):
    """Max |e| in deg per window of ``width`` s from t = 1 s."""
    e = np.degrees(np.abs(res.error))
    edges = np.arange(1.0, res.t[-1] - 1e-9, width)
    return [float(e[(res.t >= a) & (res.t < a + width)].max()) for a in edges]


def servo(omegas=(60.0, 80.0, 100.0), cases=SINE_CASES, duration=5.0):
    """The sine with the stiff hub servo (flexarm.control.hub_loop) in place of the LQG,
    on the LQG design's own feedforward tables: per omega_0, the sine cases and the
    sampled loop's spectral radius (n = 2, 4, 8 at 0.15-0.25 kg, modal damping 0.001)
    with its least-damped poles."""
    from flexarm.control.hub_loop import hub_loop_blocks

    lqg, _ = design_rig(DESIGN, SENSORS, RigTask.sine(duration=duration))
    out = {}
    for w0 in omegas:
        blocks = hub_loop_blocks(DESIGN, SENSORS, w0, lqg.sample_time)
        ctrl = _on_tables(blocks, lqg, "hub_servo")
        res = {}
        for label, n, ch in cases:
            res[label], _ = run(ctrl, plant(n, **ch), duration, tip_vibration=True)
            print(f"servo w0 {w0:g} {label:10s}", fmt(res[label]), flush=True)
        _loop_table(blocks, f"servo w0 {w0:g}", res)
        out[f"w0 {w0:g}"] = res
    return out


def plug_in(omega_0=80.0, harmonics=(1, 2, 3), decay=5.0, cases=SINE_CASES,
            iff_gains=(0.0, 300.0, 1000.0, 2000.0, 4000.0), long=20.0):
    """The servo with a plug-in internal model (flexarm.control.reference_shift) at the
    sine's harmonics: the sine cases over 5 s, the 0.25 kg plant over ``long`` s per 1 s
    window at modal damping 0, 0.001, 0.005, the sampled loop; then integral force
    feedback from the root strain, alone (the first beam modes' decay) and with the
    internal model (the loop)."""
    from flexarm.control.hub_loop import hub_loop_blocks
    from flexarm.control.reference_shift import integral_force_feedback, plug_in_resonators

    out = {}
    w_ref = 2 * np.pi * RigTask.sine().frequency
    omegas = [k * w_ref for k in harmonics]
    servo_blocks = hub_loop_blocks(DESIGN, SENSORS, omega_0, DESIGN_TS)
    blocks = plug_in_resonators(servo_blocks, SENSORS, DESIGN, DESIGN_TS, omegas, decay)
    label = f"plug-in w0 {omega_0:g} k {list(harmonics)} decay {decay:g}"
    lqg, _ = design_rig(DESIGN, SENSORS, RigTask.sine(duration=5.0))
    ctrl = _on_tables(blocks, lqg, "hub_servo_internal_model")
    for name, n, ch in cases:
        out[name], res = run(ctrl, plant(n, **ch), 5.0, tip_vibration=True)
        out[name]["windows_deg"] = _windows(res)
        print(f"{label} {name:10s}", fmt(out[name]), flush=True)
    lqg_long, _ = design_rig(DESIGN, SENSORS, RigTask.sine(duration=long))
    ctrl_long = _on_tables(blocks, lqg_long, "hub_servo_internal_model")
    for zeta in (0.0, 0.001, 0.005):
        _, res = run(ctrl_long, plant(2, tip_mass=0.25, modal_damping=zeta), long)
        out[f"long m0.25 zeta{zeta}"] = w = _windows(res)
        print(f"{label} {long:g} s, 0.25 kg, zeta {zeta}: max |e| per s "
              f"{[round(x, 4) for x in w]}", flush=True)
    _loop_table(blocks, label, out)
    for g in iff_gains:
        iff = integral_force_feedback(servo_blocks, SENSORS, DESIGN_TS, g, 1.0)
        for mass in (0.2, 0.25):
            pm = fa.ArmModel(P.replace(tip_mass=mass), 2)
            _, z, _ = analysis.block_closed_loop(iff, DESIGN_TS, SENSORS, pm)
            s = np.log(z.astype(complex)) / DESIGN_TS
            s = s[(s.imag > 0.5 * w_ref) & (s.imag < 100.0)]
            first = s[np.argmin(np.abs(s.imag - 20.0))]
            out[f"iff g{g:g} m{mass} first beam mode"] = (float(-first.real),
                                                          float(first.imag))
            print(f"iff g {g:g} m{mass}: first beam mode decay {-first.real:.3f} /s at "
                  f"{first.imag:.1f} rad/s, damping ratio {-first.real / abs(first):.3f} "
                  "(undamped plant)", flush=True)
        if g:
            both = plug_in_resonators(iff, SENSORS, DESIGN, DESIGN_TS, omegas, decay)
            _loop_table(both, f"iff g {g:g} + plug-in", out.setdefault(f"iff g{g:g}", {}),
                        ns=(2,))
    return out


def main(argv):
    which = [a for a in argv[1:] if not a.startswith("--")] or ["sine", "sine_servo", "r2r",
                                                               "hold", "linear"]
    results = {}
    if "sine" in which:
        results["sine"] = sine()
    if "sine_servo" in which:
        # the sine's default feedback (scenarios/rig_sine.toml), and the mid payloads
        mid = [(f"n2 m{m}", 2, {"tip_mass": m}) for m in (0.175, 0.225)]
        results["sine_servo"] = sine(feedback="servo", cases=SINE_CASES + mid)
    if "r2r" in which:
        results["r2r"] = rest_to_rest()
    if "hold" in which:
        results["hold"] = hold()
    if "linear" in which:
        results["linear"] = linear()
    if "compare" in which:
        results["compare_sine"] = sine(feedback="composite", cases=SINE_CASES[:4])
        results["compare_r2r"] = rest_to_rest(feedback="composite", cases=R2R_CASES[:5])
    if "variants" in which:
        sim = RigRules(reference_state="simulated")
        results["sine_simulated_ref"] = sine(sim, cases=SINE_CASES[:4])
        results["r2r_simulated_ref"] = rest_to_rest(sim, cases=R2R_CASES[:5])
        for k in (1, 3):
            results[f"r2r_k{k}"] = rest_to_rest(RigRules(payload_models=k),
                                                cases=R2R_CASES[:3])
        results["r2r_open_loop_plan"] = rest_to_rest(plan="open_loop", cases=R2R_CASES[:5])
    if "servo" in which:
        results["servo"] = servo()
    if "plug_in" in which:
        results["plug_in"] = plug_in()
    if "undamped" in which:
        und = RigRules(link_noise="robust_undamped")
        results["sine_robust_undamped"] = sine(und)
        results["r2r_robust_undamped"] = rest_to_rest(und, cases=R2R_CASES[:3] + R2R_CASES[6:8])
    if "--json" in argv:
        path = argv[argv.index("--json") + 1]
        with open(path, "w") as fh:
            json.dump(results, fh, indent=1, default=lambda o: np.asarray(o).tolist())


if __name__ == "__main__":
    main(sys.argv)
