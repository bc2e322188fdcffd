"""Sweep throughput: runs per second with 1 and 2 local workers and 1 and 2 Dask workers.

For each scenario, a Monte Carlo sweep over two arm parameters (so each point builds a
plant model and the controller's nominal model, as a robustness sweep does) is run
``--reps`` times with each executor.  The wall time covers everything ``flexarm sweep``
does except the summary: local worker processes are started anew for each sweep (that
start-up is part of a local sweep's cost), while the Dask cluster is started once and
warmed up, as an existing cluster would be.  The start-up (time to the first stored run)
and the steady rate after it are read from the store.  Also measured, in this process:
the wall and CPU time of one point's model build (resolve + build) and of its simulation.

Writes benchmarks/sweep_results.json and benchmarks/sweep_results.md.

    python benchmarks/bench_sweep.py [--runs 40] [--reps 3] [--scenario FILE ...]
                                     [--target-runs 1000]

``--target-runs N`` also runs the issue's target once, in full: an N-run Monte Carlo of the
5 s flexible closed loop (the re-tuned composite of ``flexarm reproduce``) on 2 local
workers, timed end to end as ``flexarm sweep`` runs it (summary excluded).
"""

from __future__ import annotations

import argparse
import io
import json
import os
import sqlite3
import statistics
import tempfile
import time
from pathlib import Path

from flexarm.sweep import plan_sweep, run_point, run_sweep

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
TARGET_SCENARIO = "scenarios/retuned_flexible_composite.toml"   # the target loop
DEFAULT_SCENARIOS = (TARGET_SCENARIO, "scenarios/paper_rigid_fsmc.toml",
                     "scenarios/openloop_bangbang.toml")
SAMPLE = ("arm.tip_mass=uniform(0.15,0.25)", "arm.gear_stiffness=uniform(6000,9000)")
TARGET_RUNS = 1000


def _stats(xs) -> dict:
    return {"median": statistics.median(xs), "min": min(xs), "max": max(xs), "n": len(xs)}


def _point_costs(plan, n=5) -> dict:
    """Median build and simulate time of one point in this process (warm caches).

    CPU time as well as wall time: on a shared machine the CPU time is what one point
    costs, whatever else runs.
    """
    from flexarm import simulate
    from flexarm.scenario import build, resolve

    run_point(plan.job(0))  # load the compiled kernels outside the timing
    wall = {"build_s": [], "simulate_s": []}
    cpu = {"build_s": [], "simulate_s": []}
    for i in range(n):
        job = plan.job(i % plan.n_points)
        w0, c0 = time.perf_counter(), time.process_time()
        sc = build(resolve(job["raw"], Path(job["base_dir"])))
        w1, c1 = time.perf_counter(), time.process_time()
        simulate(sc.plant, sc.controller, sc.duration, sc.disturbance, sc.x0, sc.integrator,
                 sc.recorder, sc.sensor)
        w2, c2 = time.perf_counter(), time.process_time()
        wall["build_s"].append(w1 - w0)
        wall["simulate_s"].append(w2 - w1)
        cpu["build_s"].append(c1 - c0)
        cpu["simulate_s"].append(c2 - c1)
    return {"wall": {k: statistics.median(v) for k, v in wall.items()},
            "cpu": {k: statistics.median(v) for k, v in cpu.items()}}


def _time_sweep(plan, reps, **kw) -> dict:
    """Wall time of whole sweeps, and the start-up and steady rate read from the store."""
    walls, startups, steady = [], [], []
    for _ in range(reps):
        with tempfile.TemporaryDirectory() as d:
            t_epoch, t0 = time.time(), time.perf_counter()
            out = run_sweep(plan, Path(d) / "sweep", stream=io.StringIO(), summary=False, **kw)
            walls.append(time.perf_counter() - t0)
            assert out.complete, out
            with sqlite3.connect(Path(d) / "sweep" / "results.sqlite") as c:
                first, last = c.execute("SELECT MIN(finished_at), MAX(finished_at) "
                                        "FROM runs").fetchone()
            startups.append(first - t_epoch)
            steady.append((plan.n_points - 1) / (last - first))
    rates = [plan.n_points / w for w in walls]
    return {"wall_s": _stats(walls), "runs_per_s": _stats(rates),
            "first_result_s": _stats(startups), "steady_runs_per_s": _stats(steady)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=40, help="runs per sweep (default 40)")
    ap.add_argument("--reps", type=int, default=3, help="repetitions of each sweep")
    ap.add_argument("--scenario", action="append", help="scenario file (repeatable)")
    ap.add_argument("--no-dask", action="store_true", help="local workers only")
    ap.add_argument("--out", default=str(HERE), help="folder of the result files")
    ap.add_argument("--target-runs", type=int, default=0,
                    help="also time one full N-run sweep of the target scenario")
    args = ap.parse_args(argv)
    scenarios = args.scenario or [str(ROOT / s) for s in DEFAULT_SCENARIOS]
    load_before = os.getloadavg()
    results = {"cores": os.cpu_count(), "runs": args.runs, "reps": args.reps,
               "sample": list(SAMPLE), "load_average_before": load_before, "scenarios": {}}
    # first, while no Dask cluster idles on the cores
    if args.target_runs > 0:
        print(f"target: {args.target_runs} runs of {TARGET_SCENARIO}, 2 local workers ...",
              flush=True)
        plan = plan_sweep(str(ROOT / TARGET_SCENARIO), (), SAMPLE, samples=args.target_runs,
                          seed=0)
        la0 = os.getloadavg()
        t = _time_sweep(plan, 1, workers=2)
        results["target"] = {"scenario": TARGET_SCENARIO, "runs": args.target_runs,
                             "wall_s": t["wall_s"]["median"], "limit_s": 60.0,
                             "met": t["wall_s"]["median"] <= 60.0,
                             "steady_runs_per_s": t["steady_runs_per_s"]["median"],
                             "load_average_before": la0}
    clusters = {}
    if not args.no_dask:
        from distributed import LocalCluster

        for w in (1, 2):
            clusters[w] = LocalCluster(n_workers=w, threads_per_worker=1, processes=True,
                                       host="127.0.0.1", dashboard_address=None)
    try:
        for path in scenarios:
            plan = plan_sweep(path, (), SAMPLE, samples=args.runs, seed=0)
            entry = {"point": _point_costs(plan), "executors": {}}
            for w in (1, 2):
                print(f"{Path(path).name}: {w} local worker(s) ...", flush=True)
                entry["executors"][f"local {w}"] = _time_sweep(plan, args.reps, workers=w)
            for w, cluster in clusters.items():
                print(f"{Path(path).name}: {w} Dask worker(s) ...", flush=True)
                warm = plan_sweep(path, (), SAMPLE, samples=2, seed=1)
                _time_sweep(warm, 1, scheduler=cluster.scheduler_address)
                entry["executors"][f"dask {w}"] = _time_sweep(
                    plan, args.reps, scheduler=cluster.scheduler_address)
            results["scenarios"][Path(path).name] = entry
    finally:
        for cluster in clusters.values():
            cluster.close()
    results["load_average_after"] = os.getloadavg()
    out = Path(args.out)
    (out / "sweep_results.json").write_text(json.dumps(results, indent=2) + "\n")
    (out / "sweep_results.md").write_text(_markdown(results))
    print(_markdown(results))
    return 0


def _markdown(res: dict) -> str:
    la, lb = res["load_average_before"], res["load_average_after"]
    md = ["# Sweep throughput", "",
          f"Machine: {res['cores']} cores; load average (1 min) {la[0]:.2f} before and "
          f"{lb[0]:.2f} after: a load above the core count means other work shared the "
          f"cores and slowed every column.  Monte Carlo of {res['runs']} runs over "
          f"{', '.join(res['sample'])}; median of {res['reps']} sweeps, (min - max).", "",
          "* *wall*: the whole sweep without the summary; local workers start anew with "
          "each sweep, the Dask cluster was started and warmed up before the timing;",
          "* *first result*: seconds until the first run was stored (worker start-up: "
          "imports, loading the compiled kernels);",
          "* *steady*: runs/s between the first and the last stored run;",
          f"* *{TARGET_RUNS} runs*: first result + {TARGET_RUNS} / steady rate.", ""]
    if "target" in res:
        t = res["target"]
        md += ["## Target: the full Monte Carlo", "",
               f"{t['runs']} runs of `{t['scenario']}` (5 s flexible closed loop, re-tuned "
               f"composite) on 2 local workers, one sweep timed end to end: "
               f"**{t['wall_s']:.1f} s** (limit {t['limit_s']:.0f} s: "
               f"{'met' if t['met'] else 'NOT met'}), steady {t['steady_runs_per_s']:.1f} "
               f"runs/s; load average {t['load_average_before'][0]:.2f} before.", ""]
    for name, e in res["scenarios"].items():
        p, c = e["point"]["wall"], e["point"]["cpu"]
        per_run = c["build_s"] + c["simulate_s"]
        md += [f"## {name}", "",
               f"One point in this process: build (resolve + plant and controller models) "
               f"{p['build_s'] * 1e3:.0f} ms ({c['build_s'] * 1e3:.0f} ms CPU), simulate "
               f"{p['simulate_s'] * 1e3:.0f} ms ({c['simulate_s'] * 1e3:.0f} ms CPU).  At "
               f"{per_run * 1e3:.0f} ms of CPU a run, {res['cores']} idle cores would do "
               f"{TARGET_RUNS} runs in {TARGET_RUNS * per_run / res['cores']:.0f} s.", "",
               "| executor | wall [s] | runs/s | first result [s] | steady runs/s | "
               f"speed-up (steady) | {TARGET_RUNS} runs [s] |",
               "| --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
        ex = e["executors"]
        for key, v in ex.items():
            base = ex[key.split()[0] + " 1"]["steady_runs_per_s"]["median"]
            r, w = v["runs_per_s"], v["wall_s"]
            f, st = v["first_result_s"], v["steady_runs_per_s"]
            md.append(f"| {key} | {w['median']:.2f} ({w['min']:.2f} - {w['max']:.2f}) | "
                      f"{r['median']:.2f} ({r['min']:.2f} - {r['max']:.2f}) | "
                      f"{f['median']:.2f} | {st['median']:.2f} ({st['min']:.2f} - "
                      f"{st['max']:.2f}) | {st['median'] / base:.2f}x | "
                      f"{f['median'] + TARGET_RUNS / st['median']:.0f} |")
        md.append("")
    return "\n".join(md)


if __name__ == "__main__":
    raise SystemExit(main())
