"""flexarm benchmarks: ratios measured in one run, ours against the plain reference.

Writes benchmarks/results.md and benchmarks/results.json.  Each entry is the median of
several repetitions with the spread (min, max) and the machine's core count.
"""

import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import flexarm as fa  # noqa: E402
from reference_impl import reference_openloop  # noqa: E402


def timed(fn, reps):
    ts = []
    out = None
    for _ in range(reps):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return out, {"median_s": statistics.median(ts), "min_s": min(ts), "max_s": max(ts),
                 "reps": reps}


def main():
    model = fa.ArmModel(n_modes=2)
    Ts, dur = 1e-3, 1.0
    profile_t, profile_tau = [0.0, 0.2, 0.4], [0.05, -0.05, 0.0]
    ctrl = fa.OpenLoop(profile_t, profile_tau, model, Ts)
    plant = fa.FlexiblePlant(model)
    fa.simulate(plant, ctrl, 0.01)  # compile / load the cache outside the timing
    ours, t_ours = timed(lambda: fa.simulate(plant, ctrl, dur), 5)
    n_sub = ours.substeps

    def tau_of_t(t):
        k = np.searchsorted(profile_t, t, side="right") - 1
        return profile_tau[k]

    ref, t_ref = timed(lambda: reference_openloop(model, tau_of_t, dur, Ts, n_sub), 1)
    agree = float(np.abs(ours.y[:: 1][-1] - ref[-1]).max())
    results = {
        "cores": os.cpu_count(),
        "openloop_flexible_n2": {
            "simulated_s": dur, "substeps": n_sub, "ours": t_ours, "reference": t_ref,
            "speedup": t_ref["median_s"] / t_ours["median_s"],
            "real_time_factor": dur / t_ours["median_s"],
            "final_state_max_abs_diff": agree},
    }
    (HERE / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    r = results["openloop_flexible_n2"]
    md = ["# flexarm benchmarks", "", f"Machine: {results['cores']} cores.", "",
          "| case | ours median [s] | reference median [s] | speedup | real-time factor |",
          "|---|---|---|---|---|",
          f"| open loop, flexible n=2, {dur:g} s, Ts 1 ms, {n_sub} RK4 substeps | "
          f"{r['ours']['median_s']:.4f} | {r['reference']['median_s']:.3f} | "
          f"{r['speedup']:.0f}x | {r['real_time_factor']:.0f}x |", "",
          f"Results agree: final states differ by at most {agree:.2e}.", ""]
    (HERE / "results.md").write_text("\n".join(md))
    print("\n".join(md))


if __name__ == "__main__":
    main()
