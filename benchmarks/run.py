"""flexarm benchmarks: ratios measured in one run, ours against the plain reference.

Writes benchmarks/results.md and benchmarks/results.json.  Each entry is the median of
several repetitions with the spread (min, max) and the machine's core count.  Run with
``make bench`` (``.venv/bin/python benchmarks/run.py``); it takes about 3 to 4 minutes on
a 2-core machine, most of it the two ``flexarm reproduce`` subprocesses.

    python benchmarks/run.py [--quick]   # --quick: fewer repetitions, no reproduce
"""

import argparse
import contextlib
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

import flexarm as fa  # noqa: E402
from flexarm.reproduce import PAPER  # noqa: E402
from reference_impl import (  # noqa: E402
    reference_closed_loop,
    reference_openloop,
    reference_rig_loop,
)

TS = PAPER["sample_time"]
# the re-tuned design of `flexarm reproduce` (n = 2), reused as is for the other n
DESIGN = fa.design_flexible(fa.ArmModel(n_modes=2), PAPER["sample_time"])
R_FAST = DESIGN.R
SPEEDUP_TARGET = ("speedup >= 50x per simulated second, each loop at its own step, with "
                  "agreeing results")
TARGETS = {"speedup_vs_reference": 50.0, "real_time_factor": 100.0,
           "composite_step_median_us": 10.0, "reproduce_cold_s": 20.0, "reproduce_warm_s": 8.0,
           # an animation of a 5 s run at 25 fps renders faster than it plays
           "animate_5s_25fps_s": 5.0,
           # issue 12: the rig loop (sensors, Kalman filter, feedforward table, LQR) at n = 2
           "rig_real_time_factor": 50.0}


def stats(ts):
    return {"median_s": statistics.median(ts), "min_s": min(ts), "max_s": max(ts),
            "reps": len(ts)}


def timed(fn, reps):
    ts = []
    out = None
    for _ in range(reps):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return out, stats(ts)


def scaled(st, factor):
    """A timing entry divided by ``factor`` (e.g. per simulated second)."""
    return {k: (v / factor if k.endswith("_s") else v) for k, v in st.items()}


def on_reference_state(model):
    """The arm on the paper's reference 2 sin(2 pi t) at t = 0: rates 4 pi (joint), N 4 pi."""
    x0 = model.rest_state()
    x0[model.layout.dtheta_J] = 4 * np.pi
    x0[model.layout.dtheta_M] = model.params.gear_ratio * 4 * np.pi
    return x0


def composite(model):
    return DESIGN.composite(model, fa.Sine(PAPER["reference_amplitude"],
                                           PAPER["reference_frequency"]))


def disturbance():
    return fa.Disturbance(PAPER["disturbance_amplitude"], PAPER["disturbance_frequency"])


# --- 1 + 2: the flexible closed loop against the reference --------------------------------
def timed_interleaved(fns, reps):
    """Time several callables in alternation (rep 1 of each, rep 2 of each, ...): on a
    shared machine their ratios are then measured under the same load."""
    ts = [[] for _ in fns]
    outs = [None] * len(fns)
    for _ in range(reps):
        for i, fn in enumerate(fns):
            t0 = time.perf_counter()
            outs[i] = fn()
            ts[i].append(time.perf_counter() - t0)
    return outs, [stats(t) for t in ts]


def _closed_loop_setup(nonlinearity):
    model = fa.ArmModel(n_modes=2, nonlinearity=nonlinearity)
    plant = fa.FlexiblePlant(model)
    x0 = on_reference_state(model)
    ctrl = composite(model)
    fa.simulate(plant, ctrl, 0.01, disturbance(), x0=x0)  # load / compile outside the timing
    return model, plant, x0, ctrl


def bench_closed_loop(reps, ref_reps, dur=5.0, ref_dur=0.5):
    """The re-tuned closed loop at n = 2 on the default model ("elastica", ETD4) and on
    "stiffened" (RK4, the default before issue 13), timed in alternation, each against
    the plain reference (numpy RHS + RK4 at RK4's default step)."""
    models = {nl: _closed_loop_setup(nl) for nl in (fa.NONLINEARITIES[0], "stiffened")}
    dist = disturbance()
    fns = [lambda m=m: fa.simulate(m[1], m[3], dur, dist, x0=m[2]) for m in models.values()]
    results, times = timed_interleaved(fns, reps)
    out = {}
    for (nl, (model, plant, x0, _)), ours, t_ours in zip(models.items(), results, times,
                                                         strict=True):
        n_sub = ours.substeps
        integ = fa.sim.default_integrator(plant)
        ref_sub = fa.RK4().substeps(plant, TS)
        ref_ctrl = composite(model)
        (ref_y, ref_tau), t_ref = timed(
            lambda model=model, ref_ctrl=ref_ctrl, ref_sub=ref_sub, x0=x0:
            reference_closed_loop(model, ref_ctrl, ref_dur, TS, ref_sub, x0, dist), ref_reps)
        k = ref_y.shape[0]
        ours_y = ours.y[:k]                  # ours records at 1 kHz = the sample instants
        th_o, th_r = ours_y[:, 1], ref_y[:, 1]
        u_o, u_r = model.tip_deflection(ours_y), model.tip_deflection(ref_y)
        agree = {
            "window_s": ref_dur,
            "theta_J_max_abs_diff_rad": float(np.abs(th_o - th_r).max()),
            "theta_J_peak_rad": float(np.abs(th_r).max()),
            "theta_J_rel_to_peak": float(np.abs(th_o - th_r).max() / np.abs(th_r).max()),
            "u_tip_max_abs_diff_m": float(np.abs(u_o - u_r).max()),
            "u_tip_peak_m": float(np.abs(u_r).max()),
            "u_tip_rel_to_peak": float(np.abs(u_o - u_r).max() / np.abs(u_r).max()),
            "tau_max_abs_diff_Nm": float(np.abs(ours.tau[:k - 1] - ref_tau).max()),
        }
        ours_ps = scaled(t_ours, dur)
        ref_ps = scaled(t_ref, ref_dur)
        n_rhs = round(dur / TS) * n_sub * 4
        out[nl] = {
            "case": f"full flexible closed loop, n = 2, \"{nl}\", re-tuned fuzzy SMC + discrete "
                    f"LQR (R = {R_FAST:g}), reference 2 sin(2 pi t), E = 20 sin t, Ts = 1 ms",
            "nonlinearity": nl, "integrator": integ.name, "reference_substeps": ref_sub,
            "status": ours.status, "simulated_s": dur, "reference_simulated_s": ref_dur,
            "substeps": n_sub, "ours": t_ours, "reference": t_ref,
            "ours_per_simulated_s": ours_ps, "reference_per_simulated_s": ref_ps,
            "speedup": ref_ps["median_s"] / ours_ps["median_s"],
            "real_time_factor": dur / t_ours["median_s"],
            "real_time_factor_best": dur / t_ours["min_s"],
            "reference_real_time_factor": ref_dur / t_ref["median_s"],
            "ours_ns_per_rhs_eval": t_ours["median_s"] / n_rhs * 1e9,
            "reference_us_per_rhs_eval": ref_ps["median_s"] / (
                round(ref_dur / TS) * ref_sub * 4 / ref_dur) * 1e6,
            "agreement": agree,
        }
    default, st = out[fa.NONLINEARITIES[0]], out["stiffened"]
    return {**default, "stiffened": st,
            "vs_stiffened": st["ours"]["median_s"] / default["ours"]["median_s"]}


def bench_rig(reps, ref_reps, dur=5.0, ref_dur=0.5):
    """The rig loop of ``scenarios/rig_sine_lqg.toml`` at n = 2 (default plant model, rig
    sensors with noise and quantisation, Kalman filter + LQR + feedforward table as one
    compiled block), against the plain reference: numpy RHS + RK4, the sensors in Python,
    the controller's Python ``step(t, z)``."""
    from flexarm.scenario import load_scenario

    sc = load_scenario(ROOT / "scenarios" / "rig_sine_lqg.toml")
    model, ctrl, sensors = sc.model, sc.controller, sc.sensor
    sc.run()                                      # compile outside the timing
    ours, t_ours = timed(sc.run, reps)
    ref_sub = fa.RK4().substeps(sc.plant, TS)
    x0 = model.rest_state() if sc.x0 is None else sc.x0
    (ref_y, ref_tau), t_ref = timed(
        lambda: reference_rig_loop(model, ctrl, sensors, ref_dur, TS, ref_sub, x0,
                                   sc.disturbance), ref_reps)
    k = ref_y.shape[0]
    stride = max(1, round(sc.recorder.rate * TS))     # records per sample
    ours_y, ours_tau = ours.y[::stride][:k], ours.tau[::stride][:k - 1]
    th_o, th_r = ours_y[:, 1], ref_y[:, 1]
    ours_ps, ref_ps = scaled(t_ours, dur), scaled(t_ref, ref_dur)
    return {
        "case": f"rig loop of scenarios/rig_sine_lqg.toml, n = 2, \"{model.nonlinearity}\" "
                "plant, 4 rig sensors (noise, quantisation), Kalman filter + LQR + "
                "feedforward table, 2 sin(2 pi t), E = 20 sin t, Ts = 1 ms",
        "nonlinearity": model.nonlinearity, "integrator": sc.integrator.name,
        "status": ours.status, "simulated_s": dur, "reference_simulated_s": ref_dur,
        "substeps": ours.substeps, "reference_substeps": ref_sub,
        "ours": t_ours, "reference": t_ref,
        "speedup": ref_ps["median_s"] / ours_ps["median_s"],
        "real_time_factor": dur / t_ours["median_s"],
        "reference_real_time_factor": ref_dur / t_ref["median_s"],
        "agreement": {"window_s": ref_dur,
                      "theta_J_max_abs_diff_rad": float(np.abs(th_o - th_r).max()),
                      "tau_max_abs_diff_Nm": float(np.abs(ours_tau - ref_tau).max()),
                      "tau_peak_Nm": float(np.abs(ref_tau).max())},
    }


def bench_openloop_n2(reps, dur=1.0):
    """The open-loop case of the first version of this file (kept for continuity: on
    "stiffened", RK4, the default model then)."""
    model = fa.ArmModel(n_modes=2, nonlinearity="stiffened")
    profile_t, profile_tau = [0.0, 0.2, 0.4], [0.05, -0.05, 0.0]
    ctrl = fa.OpenLoop(profile_t, profile_tau, model, TS)
    plant = fa.FlexiblePlant(model)
    fa.simulate(plant, ctrl, 0.01)
    ours, t_ours = timed(lambda: fa.simulate(plant, ctrl, dur), reps)

    def tau_of_t(t):
        return profile_tau[np.searchsorted(profile_t, t, side="right") - 1]

    ref, t_ref = timed(lambda: reference_openloop(model, tau_of_t, 0.2, TS, ours.substeps), 1)
    diff = float(np.abs(ours.y[:ref.shape[0]] - ref).max())
    ref_ps = scaled(t_ref, 0.2)
    return {"simulated_s": dur, "reference_simulated_s": 0.2, "substeps": ours.substeps,
            "ours": t_ours, "reference_per_simulated_s": ref_ps,
            "speedup": ref_ps["median_s"] / (t_ours["median_s"] / dur),
            "real_time_factor": dur / t_ours["median_s"], "state_max_abs_diff": diff}


# --- 3: cost against n --------------------------------------------------------------------
MODE_DURATIONS = {1: 0.5, 2: 0.5, 4: 0.2, 8: 0.05, 12: 0.05}


def _bench_one_n(n, reps, nonlinearity):
    dur = MODE_DURATIONS[n]
    model = fa.ArmModel(n_modes=n, nonlinearity=nonlinearity)
    plant = fa.FlexiblePlant(model)
    ol = fa.OpenLoop([0.0, 0.2, 0.4], [0.05, -0.05, 0.0], model, TS)
    fa.simulate(plant, ol, 0.002)
    r_ol, t_ol = timed(lambda: fa.simulate(plant, ol, dur), reps)
    return {"n": n, "nonlinearity": nonlinearity, "simulated_s": dur,
            "max_frequency_rad_s": model.max_frequency, "substeps": r_ol.substeps,
            "integrator": fa.sim.default_integrator(plant).name,
            "mass_points": (int(model.link.quadrature.size) if nonlinearity == "elastica"
                            else int(np.asarray(model.kernel_points[0]).size)),
            "openloop_per_simulated_s": scaled(t_ol, dur),
            "openloop_per_substep_us": t_ol["median_s"] / dur / (r_ol.substeps / TS) * 1e6,
            "ns_per_rhs_eval": t_ol["median_s"] / (round(dur / TS) * r_ol.substeps * 4) * 1e9}


def bench_modes(reps, ns=(1, 2, 4, 8, 12), nonlinearity="stiffened"):
    """Open loop (torque pulses from rest) per n; short runs for large n, scaled per second.

    Open loop rather than the composite: the cost of the plant path is what grows with n
    (the controller's cost per sample is a few us at any n).  Each model with its default
    integrator; "stiffened" (RK4) for continuity with the earlier runs, "elastica" (ETD4,
    the default) beside it.
    """
    rows = [_bench_one_n(n, reps, nonlinearity) for n in ns]
    base = rows[0]
    for row in rows:
        row["per_substep_vs_n1"] = row["openloop_per_substep_us"] / base["openloop_per_substep_us"]
    # linear in n after the step size: per-substep cost / n must not grow from n = 2 on
    per_n = [r["openloop_per_substep_us"] / r["n"] for r in rows]
    linear = all(per_n[i + 1] <= per_n[i] * 1.15 for i in range(1, len(per_n) - 1))
    return {"rows": rows, "no_worse_than_linear_after_step": linear,
            "per_substep_us_per_mode": per_n}


def bench_rhs_profile(ns=(1, 2, 4, 8, 12), reps=5):
    """ns per plant RHS evaluation of the raw compiled RK4 (no loop, no controller, no
    recording), for "elastica" (the default: its double integral on nq = 4 + 4n nodes),
    "stiffened" (foreshortening point sums) and the quadratic "paper" and "linear".  Uses
    the private kernel ``flexarm.arm.kernel.rk4_steps``; returns the error text if its
    signature has changed."""
    from flexarm.arm import kernel as pk

    rows = []
    try:
        for nl in ("elastica", "stiffened", "paper", "linear"):
            for n in ns:
                model = fa.ArmModel(n_modes=n, nonlinearity=nl)
                arrays = fa.FlexiblePlant(model).arrays()
                d = disturbance()
                x = model.rest_state()
                x[model.layout.dtheta_J] = 1.0
                x[2] = 1e-3
                work = np.empty((pk.WORK_ROWS, x.size))
                pk.rk4_steps(0.0, x.copy(), 0.1, 1e-6, 10, *arrays, d.kernel(), d.entry_code,
                             work)
                steps = max(200, int(2e4 / (1 + n * n * (nl in ("stiffened", "elastica")))))
                ts = []
                for _ in range(reps):
                    xx = x.copy()
                    t0 = time.perf_counter()
                    pk.rk4_steps(0.0, xx, 0.1, 1e-6, steps, *arrays, d.kernel(), d.entry_code,
                                 work)
                    ts.append((time.perf_counter() - t0) / (4 * steps) * 1e9)
                rows.append({"nonlinearity": nl, "n": n, "rk4_steps": steps,
                             "ns_per_rhs_median": statistics.median(ts),
                             "ns_per_rhs_min": min(ts), "ns_per_rhs_max": max(ts),
                             "reps": reps})
    except Exception as e:  # the kernel is private and may change
        return {"rows": rows, "error": f"{type(e).__name__}: {e}"}
    # per model: ns per RHS divided by n must not grow from n = 2 on (15 % allowance)
    linear = {}
    for nl in ("elastica", "stiffened", "paper", "linear"):
        per_n = [r["ns_per_rhs_min"] / r["n"] for r in rows if r["nonlinearity"] == nl]
        linear[nl] = all(per_n[i + 1] <= per_n[i] * 1.15 for i in range(1, len(per_n) - 1))
    return {"rows": rows, "linear_in_n": linear}


# --- 4: controller step latency ------------------------------------------------------------
def _numba_step_loop():
    from numba import njit

    from flexarm.control.kernel import control_step

    @njit(cache=False)
    def loop(ys, ts, refs, cp, cs, kf, aq, tab, grid, rules, centres, half_width):
        acc = 0.0
        for i in range(ys.shape[0]):
            acc += control_step(ts[i], ys[i], refs[i, 0], refs[i, 1], refs[i, 2], cp, cs, kf,
                                aq, tab, grid, rules, centres, half_width)
        return acc

    return loop


def bench_step(calls=20000, batch=100):
    from flexarm.control import kernel as ck

    model = fa.ArmModel(n_modes=2)
    x0 = on_reference_state(model)
    res = fa.simulate(fa.FlexiblePlant(model), composite(model), 1.0, disturbance(), x0=x0)
    rng = np.random.default_rng(0)
    idx = rng.integers(0, res.y.shape[0], calls)
    ys = np.ascontiguousarray(res.y[idx])       # realistic measured states of the run
    ts = np.ascontiguousarray(res.t[idx])
    c = composite(model)
    c.reset()
    c.step(0.0, ys[0])
    lat = np.empty(calls)
    for i in range(calls):
        t0 = time.perf_counter_ns()
        c.step(ts[i], ys[i])
        lat[i] = time.perf_counter_ns() - t0
    py = {"median_us": float(np.median(lat)) / 1e3, "p99_us": float(np.percentile(lat, 99)) / 1e3,
          "min_us": float(lat.min()) / 1e3, "calls": calls}
    # compiled step from a numba loop: per-call time of batches of `batch` calls
    loop = _numba_step_loop()
    cp, cs, kf, aq, tab, grid = c.kernel()
    refs = np.asarray(c.reference(ts))
    if refs.shape != (calls, 3):                 # Reference.__call__ puts (r, dr, ddr) first
        refs = refs.reshape(3, calls).T
    refs = np.ascontiguousarray(refs)
    args = (cp, cs, kf, aq, tab, grid, ck.RULES, ck.OUT_CENTRES, ck.OUT_HALF_WIDTH)
    loop(ys[:batch], ts[:batch], refs[:batch], *args)           # compile
    per = []
    for j in range(calls // batch):
        s = slice(j * batch, (j + 1) * batch)
        t0 = time.perf_counter_ns()
        loop(ys[s], ts[s], refs[s], *args)
        per.append((time.perf_counter_ns() - t0) / batch)
    per = np.array(per)
    nb = {"median_us": float(np.median(per)) / 1e3, "p99_us": float(np.percentile(per, 99)) / 1e3,
          "min_us": float(per.min()) / 1e3, "calls": calls, "batch": batch,
          "note": "per-call time of batches of compiled calls (includes one dispatch per batch)"}
    # in-loop estimate: closed loop composite minus open loop, per sample, same plant path
    plant = fa.FlexiblePlant(model)
    ol = fa.OpenLoop([0.0], [0.0], model, TS)
    fa.simulate(plant, ol, 0.01)
    _, t_ol = timed(lambda: fa.simulate(plant, ol, 2.0, disturbance(), x0=x0), 5)
    _, t_c = timed(lambda: fa.simulate(plant, c, 2.0, disturbance(), x0=x0), 5)
    inloop = (t_c["min_s"] - t_ol["min_s"]) / round(2.0 / TS) * 1e6
    return {"python_step": py, "compiled_step_numba_loop": nb,
            "in_loop_estimate_us": inloop,
            "in_loop_note": "(composite loop - open loop) / samples, best of 5 two-second runs; "
                            "noisy, can be near zero"}


# --- 5: reproduce and modes, cold and warm -------------------------------------------------
def _run_cli(args, env, cwd):
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(args, env=env, cwd=cwd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall_s": wall, "cpu_s": cpu, "returncode": p.returncode,
            "stderr_tail": p.stderr[-400:] if p.returncode else ""}


def bench_cli(do_reproduce, modes_reps=3):
    exe = str(Path(sys.executable).parent / "flexarm")
    out = {}
    with tempfile.TemporaryDirectory(prefix="flexarm-bench-") as tmp:
        tmp = Path(tmp)
        # cold: numba compiles and the closed-loop plan is designed; warm: both cached
        env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp / "numba-cache"),
                   FLEXARM_CACHE_DIR=str(tmp / "design-cache"), MPLBACKEND="Agg")
        # flexarm modes, first with the empty cache: it should not compile anything
        modes = [_run_cli([exe, "modes"], env, tmp) for _ in range(modes_reps)]
        cache_files = list((tmp / "numba-cache").rglob("*.nbi"))
        probe = subprocess.run(
            [sys.executable, "-c",
             "import sys, contextlib, io\nfrom flexarm.cli import main\n"
             "with contextlib.redirect_stdout(io.StringIO()):\n    main(['modes'])\n"
             "print(int('numba' in sys.modules))"],
            env=env, cwd=tmp, capture_output=True, text=True)
        imp = subprocess.run([sys.executable, "-c", "import time; t = time.perf_counter(); "
                              "import numba; print(time.perf_counter() - t)"],
                             env=env, cwd=tmp, capture_output=True, text=True)
        out["numba_import_s"] = float(imp.stdout.strip() or "nan")
        out["modes"] = {**stats([m["wall_s"] for m in modes]),
                        "cpu_median_s": statistics.median(m["cpu_s"] for m in modes),
                        "returncode": modes[0]["returncode"],
                        "numba_imported": probe.stdout.strip() == "1",
                        "cache_files_written": len(cache_files)}
        if do_reproduce:
            cold = _run_cli([exe, "reproduce", "--out", str(tmp / "cold")], env, tmp)
            n_cache = len(list((tmp / "numba-cache").rglob("*.nbi")))
            warm = _run_cli([exe, "reproduce", "--out", str(tmp / "warm")], env, tmp)
            out["reproduce"] = {"cold": cold, "warm": warm, "cache_index_files": n_cache,
                                "reps": 1,
                                "jit_cost_s": cold["wall_s"] - warm["wall_s"]}
            with contextlib.suppress(OSError, ValueError, KeyError):
                warm_metrics = json.loads((tmp / "warm" / "metrics.json").read_text())
                out["reproduce"]["animations"] = warm_metrics["animations"]
    return out


# --- 6: peak memory of a 60 s run at 1 kHz -------------------------------------------------
MEM_SCRIPT = r"""
import json, resource, sys, tracemalloc
sys.path.insert(0, sys.argv[1])
import flexarm as fa
from run import composite, disturbance, on_reference_state
model = fa.ArmModel(n_modes=2)
plant = fa.FlexiblePlant(model)
x0 = on_reference_state(model)
fa.simulate(plant, composite(model), 0.01, disturbance(), x0=x0)
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
tracemalloc.start()
res = fa.simulate(plant, composite(model), 60.0, disturbance(), x0=x0,
                  recorder=fa.Recorder(1000.0))
cur, peak = tracemalloc.get_traced_memory()
tracemalloc.stop()
after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"status": res.status, "records": int(res.t.size),
                  "result_MB": (res.t.nbytes + res.y.nbytes + res.tau.nbytes
                                + res.ref.nbytes) / 1e6,
                  "tracemalloc_peak_MB": peak / 1e6, "tracemalloc_retained_MB": cur / 1e6,
                  "maxrss_before_MB": before / 1024, "maxrss_after_MB": after / 1024,
                  "maxrss_growth_MB": (after - before) / 1024}))
"""


def bench_memory():
    p = subprocess.run([sys.executable, "-c", MEM_SCRIPT, str(HERE)], capture_output=True,
                       text=True, cwd=ROOT)
    if p.returncode:
        return {"error": p.stderr[-400:]}
    return json.loads(p.stdout.strip().splitlines()[-1])


# --- 6b: a long hold (issue 24): memory bounded by the record, time linear in duration --
def bench_long_hold(durations=(200.0, 2000.0)):
    """``flexarm simulate`` of rig_rest_to_rest.toml held for each duration at
    record_rate = 100 Hz, each in its own process (its peak RSS, its wall time); the
    ratio of the wall time per simulated second between the longest and the shortest is
    1 for a run whose time is linear in its duration."""
    base = (ROOT / "scenarios" / "rig_rest_to_rest.toml").read_text()
    out = {}
    for dur in durations:
        with tempfile.TemporaryDirectory() as d:
            scen = Path(d) / "hold.toml"
            scen.write_text(base.replace("duration = 3.5",
                                         f"duration = {dur:g}\nrecord_rate = 100"))
            code = ("import resource, sys, time; from flexarm.cli import main; "
                    "t = time.perf_counter(); rc = main(sys.argv[1:]); "
                    "print('BENCH', time.perf_counter() - t, "
                    "resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6, rc)")
            # the first run designs (or reads the design cache); time the simulation of a
            # second process that reads it
            for _ in range(2):
                p = subprocess.run([sys.executable, "-c", code, "simulate", str(scen), "--out",
                                    str(Path(d) / "o")], capture_output=True, text=True,
                                   cwd=ROOT)
            line = [x for x in p.stdout.splitlines() if x.startswith("BENCH")]
            if p.returncode or not line:
                return {"error": (p.stderr or p.stdout)[-400:]}
            _, wall, rss, rc = line[-1].split()
            out[f"{dur:g}"] = {"wall_s": float(wall), "peak_rss_GB": float(rss)}
    lo, hi = out[f"{min(durations):g}"], out[f"{max(durations):g}"]
    out["time_per_s_ratio"] = ((hi["wall_s"] / max(durations))
                               / (lo["wall_s"] / min(durations)))
    return out


# --- 7: flexarm animate ---------------------------------------------------------------------
def bench_animation(reps, dur=5.0, fps=25.0):
    """``animate`` of the re-tuned closed loop (5 s at 25 fps: 125 frames), GIF and MP4."""
    from flexarm.io.animation import SIZE_PX, animate

    model = fa.ArmModel(n_modes=2)
    res = fa.simulate(fa.FlexiblePlant(model), composite(model), dur, disturbance(),
                      x0=on_reference_state(model))
    cols = res.columns()
    out = {"simulated_s": dur, "fps": fps, "size_px": list(SIZE_PX)}
    try:
        import imageio_ffmpeg  # noqa: F401

        fmts = ("gif", "mp4")
    except ImportError:
        fmts = ("gif",)
    with tempfile.TemporaryDirectory(prefix="flexarm-bench-") as tmp:
        for fmt in fmts:
            path = Path(tmp) / f"arm.{fmt}"
            info, st = timed(lambda path=path: animate(model, cols, path, fps), reps)
            out[fmt] = {**st, "frames": info.frames, "bytes": path.stat().st_size,
                        "ms_per_frame": st["median_s"] / info.frames * 1e3}
    return out


# --- report --------------------------------------------------------------------------------
def fmt_t(st, scale=1.0, unit="s", spec=".4g"):
    return (f"{st['median_s'] * scale:{spec}} {unit} "
            f"[{st['min_s'] * scale:{spec}}, {st['max_s'] * scale:{spec}}]")


def met(ok):
    return "met" if ok else "NOT met"


def report(r):
    cl, st, mo, cli, mem = r["closed_loop"], r["step"], r["modes"], r["cli"], r["memory"]
    cs = cl["stiffened"]

    def agrees(c):
        # the same integrator as the reference (RK4): to rounding, 1e-6 being generous;
        # ETD4 against the reference's RK4: within the two integrators' own errors against
        # DOP853 in this loop (ETD4 7e-7, RK4 1e-6 of peak: tests/test_integrator.py), 1e-5
        tol = 1e-6 if c["integrator"] == "RK4" else 1e-5
        a = c["agreement"]
        return a["theta_J_rel_to_peak"] < tol and a["u_tip_rel_to_peak"] < tol

    ag = cl["agreement"]
    tg = {
        SPEEDUP_TARGET:
            min(cl["speedup"], cs["speedup"]) >= TARGETS["speedup_vs_reference"]
            and agrees(cl) and agrees(cs),
        ">= 100x real time warm, the default model (elastica + ETD4; issue 13 asks 50x)":
            cl["real_time_factor"] >= TARGETS["real_time_factor"],
        ">= 100x real time warm, stiffened + RK4 (the default before issue 13)":
            cs["real_time_factor"] >= TARGETS["real_time_factor"],
        "composite step <= 10 us median (compiled)":
            st["compiled_step_numba_loop"]["median_us"] <= TARGETS["composite_step_median_us"],
        "composite step <= 10 us median (Python-level step)":
            st["python_step"]["median_us"] <= TARGETS["composite_step_median_us"],
        "cost no worse than linear in n after the step size":
            mo["no_worse_than_linear_after_step"],
    }
    rg = r["rig"]
    ra = rg["agreement"]
    tg[">= 50x real time warm, the rig loop (issue 12), agreeing with the reference"] = (
        rg["status"] == 0 and rg["real_time_factor"] >= TARGETS["rig_real_time_factor"]
        # the two integrators' errors fed through the loop: well under 0.1 % of the peak
        and ra["tau_max_abs_diff_Nm"] < 1e-3 * ra["tau_peak_Nm"])
    an = r["animation"]
    tg["animate 5 s at 25 fps (GIF) <= 5 s"] = (an["gif"]["median_s"]
                                                 <= TARGETS["animate_5s_25fps_s"])
    if "reproduce" in cli:
        rp = cli["reproduce"]
        tg["reproduce <= 20 s cold"] = (rp["cold"]["returncode"] == 0
                                        and rp["cold"]["wall_s"] <= TARGETS["reproduce_cold_s"])
        tg["reproduce <= 8 s warm"] = (rp["warm"]["returncode"] == 0
                                       and rp["warm"]["wall_s"] <= TARGETS["reproduce_warm_s"])
    r["targets"] = {k: bool(v) for k, v in tg.items()}
    L = ["# flexarm benchmarks", "",
         f"Machine: {r['cores']} cores (os.cpu_count()), {r['platform']}, Python "
         f"{r['python']}, numba {r['numba']}. Run at {r['date']}, total {r['total_s']:.0f} s.",
         "Timings are median [min, max] of the stated repetitions, all measured in this one "
         "run; the machine may be shared, so compare the ratios rather than absolute times.",
         "", "## Targets", "", "| target | result | |", "|---|---|---|"]
    vals = {
        SPEEDUP_TARGET:
            f"{cl['speedup']:.0f}x (elastica: ETD4, 3 substeps, against the reference's RK4 at "
            f"its 11; {cl['reference_us_per_rhs_eval'] * 1e3 / cl['ours_ns_per_rhs_eval']:.0f}x "
            f"per RHS evaluation; u_tip rel. diff {ag['u_tip_rel_to_peak']:.1e}), "
            f"{cs['speedup']:.0f}x (stiffened, the same RK4 step, "
            f"{cs['agreement']['u_tip_rel_to_peak']:.1e})",
        ">= 100x real time warm, the default model (elastica + ETD4; issue 13 asks 50x)":
            f"{cl['real_time_factor']:.1f}x",
        ">= 100x real time warm, stiffened + RK4 (the default before issue 13)":
            f"{cs['real_time_factor']:.1f}x",
        "composite step <= 10 us median (compiled)":
            f"{st['compiled_step_numba_loop']['median_us']:.3f} us",
        "composite step <= 10 us median (Python-level step)":
            f"{st['python_step']['median_us']:.2f} us",
        "cost no worse than linear in n after the step size":
            "per-substep cost / n: " + ", ".join(
                f"{v:.2f}" for v in mo["per_substep_us_per_mode"]) + " us",
    }
    vals[">= 50x real time warm, the rig loop (issue 12), agreeing with the reference"] = (
        f"{rg['real_time_factor']:.1f}x ({rg['speedup']:.0f}x the reference, whose RK4 takes "
        f"{rg['reference_substeps']} substeps to ETD4's {rg['substeps']}; torques within "
        f"{ra['tau_max_abs_diff_Nm'] / ra['tau_peak_Nm']:.1e} of the peak)")
    vals["animate 5 s at 25 fps (GIF) <= 5 s"] = (f"{an['gif']['median_s']:.2f} s "
                                                   f"({an['gif']['frames']} frames)")
    if "reproduce" in cli:
        vals["reproduce <= 20 s cold"] = f"{cli['reproduce']['cold']['wall_s']:.1f} s"
        vals["reproduce <= 8 s warm"] = f"{cli['reproduce']['warm']['wall_s']:.1f} s"
    for k, ok in tg.items():
        L.append(f"| {k} | {vals[k]} | {met(ok)} |")
    L += ["", "## Full flexible closed loop against the reference", "",
          "The re-tuned composite, n = 2, initial state on the reference (dtheta_J = 4 pi, "
          "dtheta_M = N 4 pi), on the default model and on the default before issue 13, "
          "timed in alternation (one repetition of each in turn) so that their ratio is "
          "measured under the same load. The reference integrates by RK4 at its default "
          "step.", "",
          "| loop | integrator | substeps | simulated | wall, median [min, max] | per "
          "simulated second | real-time factor, median (best) |",
          "|---|---|---|---|---|---|---|"]
    for c in (cl, cs):
        L.append(f"| flexarm, {c['nonlinearity']} | {c['integrator']} | {c['substeps']} | "
                 f"{c['simulated_s']:g} s | {fmt_t(c['ours'])} | "
                 f"{fmt_t(c['ours_per_simulated_s'])} | {c['real_time_factor']:.1f}x "
                 f"({c['real_time_factor_best']:.0f}x) |")
    for c in (cl, cs):
        L.append(f"| reference (numpy RHS + RK4 in Python), {c['nonlinearity']} | RK4 | "
                 f"{c['reference_substeps']} | {c['reference_simulated_s']:g} s | "
                 f"{fmt_t(c['reference'])} | {fmt_t(c['reference_per_simulated_s'])} | "
                 f"{c['reference_real_time_factor']:.3f}x |")
    L += ["", f"The default model runs at {cl['vs_stiffened']:.2f}x the speed of the "
          f"stiffened + RK4 loop ({1 / cl['vs_stiffened']:.2f}x its time): its RHS costs about "
          "5x the stiffened one at n = 2, ETD4 takes 3 substeps where RK4 takes 11, and ETD4 "
          "freezes its linear part on the mass matrix once per sample. "
          f"Speedup against the reference (per simulated second): **{cl['speedup']:.0f}x** "
          f"(elastica), {cs['speedup']:.0f}x (stiffened). The reference is slow, so it runs "
          "over the first "
          f"{cl['reference_simulated_s']:g} s only and its time is scaled per simulated second. "
          "Its torque comes from the same controller object's Python-level `step(t, y)` "
          "(one call per sample; the law itself is the compiled `control_step`), so the "
          "comparison isolates the plant integration and the loop.",
          f"Cost per RHS evaluation: flexarm {cl['ours_ns_per_rhs_eval']:.0f} ns (elastica) and "
          f"{cs['ours_ns_per_rhs_eval']:.0f} ns (stiffened), loop and controller included; "
          f"reference {cl['reference_us_per_rhs_eval']:.1f} / "
          f"{cs['reference_us_per_rhs_eval']:.1f} us.", ""]
    ra = rg["agreement"]
    L += ["## The rig loop against the reference", "",
          f"{rg['case']}. Ours: the whole loop compiled (sensors, noise, quantisation, the "
          "Kalman filter, LQR and feedforward table as one linear block; "
          f"{rg['integrator']}, {rg['substeps']} substeps). The reference: numpy RHS and RK4 "
          f"({rg['reference_substeps']} substeps), the sensors in Python "
          "(`SensorSet.exact`, the same seeded noise, `quantize`) and the same controller "
          "object's Python `step(t, z)`.", "",
          "| loop | simulated | wall, median [min, max] | real-time factor |",
          "|---|---|---|---|",
          f"| flexarm | {rg['simulated_s']:g} s | {fmt_t(rg['ours'])} | "
          f"{rg['real_time_factor']:.1f}x |",
          f"| reference | {rg['reference_simulated_s']:g} s | {fmt_t(rg['reference'])} | "
          f"{rg['reference_real_time_factor']:.3f}x |", "",
          f"Speedup per simulated second: **{rg['speedup']:.0f}x**. Over the reference's "
          f"{ra['window_s']:g} s the hub angles differ by at most "
          f"{ra['theta_J_max_abs_diff_rad']:.1e} rad and the torques by "
          f"{ra['tau_max_abs_diff_Nm']:.1e} N m (peak {ra['tau_peak_Nm']:.3f} N m): the two "
          "integrators' errors, fed through the loop.", ""]
    for c in (cl, cs):
        ag = c["agreement"]
        L += [f"Agreement with the reference, {c['nonlinearity']}, over the common "
              f"{ag['window_s']:g} s at the 1 kHz samples: max |theta_J "
              f"difference| = {ag['theta_J_max_abs_diff_rad']:.2e} rad "
              f"({ag['theta_J_rel_to_peak']:.1e} of the peak {ag['theta_J_peak_rad']:.3f} rad); "
              f"max |u_tip difference| = {ag['u_tip_max_abs_diff_m']:.2e} m "
              f"({ag['u_tip_rel_to_peak']:.1e} of the peak {ag['u_tip_peak_m'] * 1e3:.1f} mm); "
              f"max |torque difference| = {ag['tau_max_abs_diff_Nm']:.1e} N m"
              + (" (ETD4 against RK4: the two integrators' errors, both far below the "
                 "model's)." if c["integrator"] != "RK4" else " (the same integrator)."), ""]
    ol = r["openloop_n2"]
    L += [f"Open loop (torque pulses), n = 2, {ol['simulated_s']:g} s: "
          f"{fmt_t(ol['ours'])}, {ol['real_time_factor']:.0f}x real time, "
          f"{ol['speedup']:.0f}x the reference (run over {ol['reference_simulated_s']:g} s); "
          f"states differ by at most {ol['state_max_abs_diff']:.1e}.", "",
          "## Cost against the number of modes", "",
          "Open loop (torque pulses from rest), flexible plant; runs of "
          + ", ".join(f"{d:g} s (n = {n})" for n, d in MODE_DURATIONS.items())
          + ", scaled per simulated second. Each model with its default integrator: RK4's "
          f"substeps follow from the fastest mode (omega_max h <= {fa.RK4().omega_h:g}), "
          "ETD4's from the fastest beam mode (omega_b h <= 0.5, at least 3). 'points' are "
          "the stiffened model's mass points or the elastica's nodes.", "",
          "| model | n | omega_max [rad/s] | integrator, substeps | points | open loop per "
          "sim. s | per substep [us] | per substep / n [us] | per RHS [ns] |",
          "|---|---|---|---|---|---|---|---|---|"]
    for m in (r["modes_elastica"], mo):
        for row, pn in zip(m["rows"], m["per_substep_us_per_mode"], strict=True):
            L.append(f"| {row['nonlinearity']} | {row['n']} | "
                     f"{row['max_frequency_rad_s']:.0f} | {row['integrator']}, "
                     f"{row['substeps']} | {row['mass_points']} | "
                     f"{fmt_t(row['openloop_per_simulated_s'])} | "
                     f"{row['openloop_per_substep_us']:.2f} | {pn:.2f} | "
                     f"{row['ns_per_rhs_eval']:.0f} |")
    prof = r["rhs_profile"]
    L += ["", "Profile: ns per RHS evaluation of the raw compiled RK4 "
          "(`flexarm.arm.kernel.rk4_steps`, "
          "no loop / controller / recording), median [min, max] of 5:", "",
          "| n | elastica (default) [ns] | stiffened [ns] | paper (quadratic) [ns] | "
          "linear [ns] |", "|---|---|---|---|---|"]
    by = {(row["nonlinearity"], row["n"]): row for row in prof["rows"]}
    for n in sorted({row["n"] for row in prof["rows"]}):
        cells = []
        for nl in ("elastica", "stiffened", "paper", "linear"):
            row = by.get((nl, n))
            cells.append(f"{row['ns_per_rhs_median']:.0f} [{row['ns_per_rhs_min']:.0f}, "
                         f"{row['ns_per_rhs_max']:.0f}]" if row else "-")
        L.append("| " + " | ".join([str(n)] + cells) + " |")
    if "error" in prof:
        L.append(f"\nprofile stopped: {prof['error']}")
    else:
        L += ["", "Per RHS evaluation, cost / n not growing from n = 2 on (15 % allowance, "
              "min of 5): " + ", ".join(f"{k} {met(v)}" for k, v in prof["linear_in_n"].items())
              + ". The elastica's double integral costs O(nq^2 n) = O(n^3); the stiffened "
              "model's kinetic energy is quartic in q (its mass-point sums are O(n^2) points "
              "of O(n^2) work at the sizes tried, O(n^4)); the quadratic models cost O(n^2) "
              "through C, which the fixed cost hides up to n = 12."]
    py, nb = st["python_step"], st["compiled_step_numba_loop"]
    L += ["", "Linear in n after the step size: the per-substep cost divided by n must not grow "
          f"from n = 2 on (15 % noise allowance): stiffened "
          f"{met(mo['no_worse_than_linear_after_step'])}, elastica "
          f"{met(r['modes_elastica']['no_worse_than_linear_after_step'])}.",
          "", "## Controller step latency (composite, n = 2)", "",
          "| path | median [us] | p99 [us] | min [us] | calls |", "|---|---|---|---|---|",
          f"| Python-level `step(t, y)` (perf_counter_ns per call) | {py['median_us']:.2f} | "
          f"{py['p99_us']:.2f} | {py['min_us']:.2f} | {py['calls']} |",
          f"| compiled `control_step` from a numba loop (per call, batches of {nb['batch']}) | "
          f"{nb['median_us']:.3f} | {nb['p99_us']:.3f} | {nb['min_us']:.3f} | {nb['calls']} |",
          "", f"In-loop estimate (composite closed loop minus open loop, per sample): "
          f"{st['in_loop_estimate_us']:.2f} us (best of 5 two-second runs each; within the "
          "noise of a shared machine, so it can come out negative: read it as "
          "'a few us at most').", ""]
    md = cli["modes"]
    L += ["## Command line, cold and warm caches", "",
          "Subprocesses of the installed `flexarm`, `NUMBA_CACHE_DIR` and "
          "`FLEXARM_CACHE_DIR` (the closed-loop plan of the rig's move, "
          "`flexarm._design_cache`) set to fresh empty directories (cold) and reused "
          "(warm). One repetition each for `reproduce`.", "",
          "| command | wall [s] | CPU [s] | exit |", "|---|---|---|---|",
          f"| `flexarm modes` (x{md['reps']}) | {fmt_t(md, spec='.3f')} | "
          f"{md['cpu_median_s']:.2f} | {md['returncode']} |"]
    if "reproduce" in cli:
        rp = cli["reproduce"]
        L += [f"| `flexarm reproduce`, cold cache | {rp['cold']['wall_s']:.1f} | "
              f"{rp['cold']['cpu_s']:.1f} | {rp['cold']['returncode']} |",
              f"| `flexarm reproduce`, warm cache | {rp['warm']['wall_s']:.1f} | "
              f"{rp['warm']['cpu_s']:.1f} | {rp['warm']['returncode']} |", "",
              f"Cost of the cold caches in `reproduce` (cold - warm wall: numba compiling "
              f"and the closed-loop plan designed): {rp['jit_cost_s']:.1f} s."]
    if "reproduce" in cli and cli["reproduce"].get("animations"):
        L += ["", "Of the warm `reproduce`, its two GIFs (`report.md`, 'Animations'): "
              + ", ".join(f"{k} {v['frames']} frames at {v['fps']:g} fps in "
                          f"{v['render_s']:.2f} s" for k, v in
                          cli["reproduce"]["animations"].items()) + "."]
    L += ["", f"`flexarm modes` imports numba: {md['numba_imported']}; numba cache index files "
          f"it wrote into the empty cache: {md['cache_files_written']} (no JIT cost when 0); "
          f"`import numba` alone takes {cli['numba_import_s']:.2f} s here.",
          "", "## Peak memory: 60 s closed loop recorded at 1 kHz", ""]
    if "error" in mem:
        L.append(f"failed: {mem['error']}")
    else:
        L += [f"Composite on the flexible plant (n = 2), {mem['records']} records, status "
              f"{mem['status']}: result arrays {mem['result_MB']:.1f} MB; tracemalloc peak of the "
              f"`simulate` call {mem['tracemalloc_peak_MB']:.1f} MB (retained "
              f"{mem['tracemalloc_retained_MB']:.1f} MB); max RSS {mem['maxrss_before_MB']:.0f} "
              f"MB before, {mem['maxrss_after_MB']:.0f} MB after (growth "
              f"{mem['maxrss_growth_MB']:.1f} MB), in a fresh subprocess."]
    lh = r.get("long_hold", {})
    L += ["", "## A long hold: `flexarm simulate` of rig_rest_to_rest.toml at record_rate = "
          "100 Hz", ""]
    if "error" in lh:
        L.append(f"failed: {lh['error']}")
    elif lh:
        L += ["| duration | wall (simulate, design cached) | peak RSS |", "|---|---|---|"]
        L += [f"| {k} s | {v['wall_s']:.1f} s | {v['peak_rss_GB']:.2f} GB |"
              for k, v in lh.items() if isinstance(v, dict)]
        L += ["", f"Wall time per simulated second, longest over shortest: "
              f"{lh['time_per_s_ratio']:.2f} (1 = linear in the duration; the shorter run "
              "carries the fixed cost of start-up and compilation)."]
    L += ["", "## Animation: `flexarm animate`", "",
          f"The closed loop above, {an['simulated_s']:g} s drawn at {an['fps']:g} fps, "
          f"{an['size_px'][0]} x {an['size_px'][1]} px: the arm, its trace and the two insets "
          "blitted over a background drawn once (`flexarm.io.animation`). Wall time of "
          "`animate` (set-up, every frame, encoding, the atomic write).", "",
          "| format | frames | wall, median [min, max] | per frame | file |",
          "|---|---|---|---|---|"]
    for fmt in ("gif", "mp4"):
        if fmt in an:
            a = an[fmt]
            L.append(f"| {fmt.upper()} | {a['frames']} | {fmt_t(a, spec='.3g')} | "
                     f"{a['ms_per_frame']:.1f} ms | {a['bytes'] / 1e6:.2f} MB |")
    if "mp4" not in an:
        L.append("\nMP4 not measured: imageio-ffmpeg is not installed.")
    L.append("")
    return "\n".join(L)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repetitions, no reproduce")
    ap.add_argument("--long", action="store_true",
                    help="also the 20000 s hold of issue 24 (some 6 minutes)")
    a = ap.parse_args(argv)
    import numba

    t_start = time.perf_counter()
    reps = 3 if a.quick else 5
    r = {"cores": os.cpu_count(), "platform": platform.platform(),
         "python": platform.python_version(), "numba": numba.__version__,
         "date": time.strftime("%Y-%m-%d %H:%M:%S"), "targets_spec": TARGETS}
    sections = [("closed_loop", lambda: bench_closed_loop(reps, 1 if a.quick else 3)),
                ("rig", lambda: bench_rig(reps, 1 if a.quick else 2)),
                ("openloop_n2", lambda: bench_openloop_n2(reps)),
                ("modes", lambda: bench_modes(2 if a.quick else 3)),
                ("modes_elastica", lambda: bench_modes(2 if a.quick else 3,
                                                       nonlinearity="elastica")),
                ("rhs_profile", bench_rhs_profile),
                ("step", bench_step),
                ("memory", bench_memory),
                ("long_hold", (lambda: bench_long_hold((200.0, 2000.0, 20000.0))) if a.long
                 else bench_long_hold),
                ("animation", lambda: bench_animation(2 if a.quick else 3)),
                ("cli", lambda: bench_cli(not a.quick))]
    for key, fn in sections:
        t0 = time.perf_counter()
        r[key] = fn()
        print(f"[bench] {key}: {time.perf_counter() - t0:.1f} s", flush=True)
    r["total_s"] = time.perf_counter() - t_start
    md = report(r)
    (HERE / "results.json").write_text(json.dumps(r, indent=2, default=float) + "\n")
    (HERE / "results.md").write_text(md)
    print(md)


if __name__ == "__main__":
    main()
