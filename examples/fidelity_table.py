"""Regenerate the fidelity tables of ``docs/fidelity.md`` (issues 6 and 13).

The geometrically exact oracle of the tests (``tests/geometric_beam.py``: an inextensible
Euler elastica of the whole motor - gear - hub - beam - payload chain) is run on the
open-loop torques of ``TABLE_CASES`` and of the two paper-amplitude cases of issue 13
(``paper_amplitude_case``, the hub onto 2 and 2.5 sin(2 pi t)); flexarm's plant is run on
the same sampled torques for every option of ``flexarm.NONLINEARITIES`` and n = 2..6, each
with its default integrator (ETD4 for "elastica" and "linear", RK4 otherwise), and the
tables give the largest error of theta_J and of the hub-frame tip deflection u_tip in % of
that signal's peak over the run.  For the paper-amplitude case also the cost: the median
wall time of three warm runs per simulated second, measured one after the other in the
main process once the table's jobs are done.  Also: the same comparison against the
oracle with a small-slope bending energy (a diagnostic), the spin-up above omega_1, and
optionally the oracle's own convergence.

Usage (from the repository root)::

    .venv/bin/python examples/fidelity_table.py            # print the tables
    .venv/bin/python examples/fidelity_table.py --write    # and update docs/fidelity.md
    .venv/bin/python examples/fidelity_table.py --convergence --write

About 6 minutes with two processes on an idle machine (``--jobs``); ``--convergence``
adds about 5.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import re
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import flexarm as fa  # noqa: E402
from geometric_beam import (  # noqa: E402
    TABLE_CASES,
    GeometricArm,
    SpinUp,
    paper_amplitude_case,
    percent_of_peak,
    run_flexarm,
    run_oracle,
    run_spin_up_flexarm,
    run_spin_up_oracle,
)

P = fa.TABLE_I
N_MODES = (2, 3, 4, 5, 6)
#: issue 13's cases, after TABLE_CASES in the job indices
PAPER_CASES = (paper_amplitude_case(P), paper_amplitude_case(P, 2.5, "larger (2.5 rad)"))
CASES = TABLE_CASES + PAPER_CASES
NP = len(TABLE_CASES)  # index of the first paper-amplitude case
SPIN = SpinUp(speed=27.0, ramp=2.0, duration=4.0)
DOC = ROOT / "docs" / "fidelity.md"


# --- tasks (top level, so that worker processes can run them) ----------------------------
def _task(job):
    kind = job[0]
    if kind == "oracle":
        _, ci, bending = job
        r = run_oracle(GeometricArm.from_params(P, bending=bending), CASES[ci])
    elif kind == "flexarm":
        _, option, n, ci = job
        r = run_flexarm(P, n, option, CASES[ci])
    elif kind == "spin_flexarm":
        _, option, n = job
        r = run_spin_up_flexarm(P, n, option, SPIN)
    elif kind == "spin_oracle":
        r = run_spin_up_oracle(GeometricArm.from_params(P), SPIN)
    elif kind == "convergence":
        _, kw, rtol, atol_scale, ci, duration = job
        case = dataclasses.replace(TABLE_CASES[ci], duration=duration)
        r = run_oracle(GeometricArm.from_params(P, **dict(kw)), case, rtol=rtol,
                       atol_scale=atol_scale)
    elif kind == "guard":
        _, option = job
        case = dataclasses.replace(TABLE_CASES[1], duration=0.1)
        a = run_flexarm(P, 2, option, case)
        b = run_flexarm(P, 2, option, case, method="solve_ivp")
        r = {"ok": a["ok"] and b["ok"], "seconds": a["seconds"] + b["seconds"],
             "u": percent_of_peak(a["u_tip"], b["u_tip"]) if a["ok"] and b["ok"] else None,
             "message": a["message"] or b["message"]}
    else:
        raise ValueError(kind)
    r.pop("x", None)  # the states are not needed here: keep the pickles small
    return job, r


def _run_all(jobs, n_jobs):
    out = {}
    if n_jobs <= 1:
        for j in jobs:
            k, r = _task(j)
            out[k] = r
            print(f"  done {k} ({r['seconds']:.1f} s)", file=sys.stderr, flush=True)
        return out
    with ProcessPoolExecutor(max_workers=n_jobs) as ex:
        for k, r in ex.map(_task, jobs):
            out[k] = r
            print(f"  done {k} ({r['seconds']:.1f} s)", file=sys.stderr, flush=True)
    return out


# --- formatting ---------------------------------------------------------------------
def _fmt(x):
    if x is None or not math.isfinite(x):
        return "fails"
    if x >= 10:
        return f"{x:.1f}"
    if x >= 0.1:
        return f"{x:.2f}"
    if x >= 0.001:
        return f"{x:.3f}"
    return f"{x:.1e}"


def _failure(r):
    m = re.search(r"diverged at t = ([0-9.e+-]+) s", r["message"])
    return f"diverges at {float(m.group(1)):.3g} s" if m else "fails"


def _cell(f, o):
    if not f["ok"]:
        return _failure(f)
    return (f"{_fmt(percent_of_peak(f['theta_J'], o['theta_J']))} / "
            f"{_fmt(percent_of_peak(f['u_tip'], o['u_tip']))}")


def cases_table(res, cases=range(NP)):
    lines = ["| case | motor torque | peak hub speed | peak u_tip | oracle run |",
             "|---|---|---|---|---|"]
    for ci in cases:
        c = CASES[ci]
        o = res[("oracle", ci, "exact")]
        lines.append(f"| {c.name} | {c.describe()} | {np.abs(o['dtheta_J']).max():.2f} rad/s "
                     f"| {1e3 * np.abs(o['u_tip']).max():.1f} mm | {o['seconds']:.0f} s |")
    return "\n".join(lines)


def error_table(res, bending="exact", n_modes=N_MODES):
    head = "| model | n | " + " | ".join(c.name for c in TABLE_CASES) + " |"
    lines = [head, "|---|---|" + "---|" * len(TABLE_CASES)]
    for option in fa.NONLINEARITIES:
        for n in n_modes:
            cells = [_cell(res[("flexarm", option, n, ci)], res[("oracle", ci, bending)])
                     for ci in range(len(TABLE_CASES))]
            lines.append(f"| {option} | {n} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def paper_table(res, cost):
    """Issue 13: every option on the paper-amplitude cases, with the cost."""
    head = ("| model | n | " + " | ".join(CASES[ci].name for ci in range(NP, len(CASES)))
            + " | integrator | wall time per simulated second |")
    lines = [head, "|---|---|" + "---|" * (len(CASES) - NP) + "---|---|"]
    for option in fa.NONLINEARITIES:
        for n in N_MODES:
            cells = [_cell(res[("flexarm", option, n, ci)], res[("oracle", ci, "exact")])
                     for ci in range(NP, len(CASES))]
            name, sub, sec = cost[(option, n)]
            cells += [f"{name}, {sub} substeps",
                      f"{1e3 * sec:.3g} ms" if sec is not None else "- (diverges)"]
            lines.append(f"| {option} | {n} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def measure_cost(option, n, reps=3):
    """(integrator, substeps per sample, median wall s per simulated s) of the default
    integrator on the paper-amplitude case; None for a run that does not complete."""
    case = PAPER_CASES[0]
    model = fa.ArmModel(P, n, option)
    integ = fa.sim.default_integrator(fa.FlexiblePlant(model))
    sub = integ.substeps(fa.FlexiblePlant(model), case.sample)
    run_flexarm(P, n, option, case)  # warm: compiled, cached
    runs = [run_flexarm(P, n, option, case) for _ in range(reps)]
    if not all(r["ok"] for r in runs):
        return integ.name, sub, None
    return integ.name, sub, float(np.median([r["seconds"] for r in runs])) / case.duration


def spin_table(res, n_modes):
    o = res[("spin_oracle",)]
    lines = ["| model | n | outcome | max abs u_tip while held | hub speed at the end | "
             "u_tip error vs oracle (% of peak) |", "|---|---|---|---|---|---|"]
    lines.append(f"| oracle (exact beam) | - | holds | {1e3 * o['max_u_hold']:.2f} mm | "
                 f"{o['dtheta_J'][-1]:.2f} rad/s | - |")
    for option in fa.NONLINEARITIES:
        for n in n_modes:
            r = res[("spin_flexarm", option, n)]
            if r["ok"]:
                err = percent_of_peak(r["u_tip"], o["u_tip"])
                lines.append(f"| {option} | {n} | holds | {1e3 * r['max_u_hold']:.2f} mm | "
                             f"{r['dtheta_J'][-1]:.2f} rad/s | {_fmt(err)} |")
            else:
                m = re.search(r"diverged at t = ([0-9.e+-]+) s", r["message"])
                t = float(m.group(1)) if m else float("nan")
                lines.append(f"| {option} | {n} | diverges at {t:.3g} s (hub at "
                             f"{r['dtheta_J'][-1]:.1f} rad/s) | - | - | - |")
    return "\n".join(lines)


CONVERGENCE = (  # (label, GeometricArm keywords, rtol, atol scale)
    ("reference: 16 Legendre, 12 shapes, 48 nodes, rtol 1e-11",
     {"n_legendre": 16, "n_shapes": 12, "n_quad": 48}, 1e-11, 1e-8),
    ("default: 14 Legendre, 8 shapes, 32 nodes, rtol 1e-9",
     {"n_legendre": 14, "n_shapes": 8, "n_quad": 32}, 1e-9, 1e-6),
    ("6 shapes", {"n_legendre": 14, "n_shapes": 6, "n_quad": 32}, 1e-9, 1e-6),
    ("4 shapes", {"n_legendre": 14, "n_shapes": 4, "n_quad": 32}, 1e-9, 1e-6),
    ("24 nodes", {"n_legendre": 14, "n_shapes": 8, "n_quad": 24}, 1e-9, 1e-6),
    ("rtol 1e-8", {"n_legendre": 14, "n_shapes": 8, "n_quad": 32}, 1e-8, 1e-5),
)
CONV_CASE, CONV_DURATION = 2, 1.0  # the large bang-bang, its first second


def convergence_table(res):
    ref = res[("convergence", *_conv_key(CONVERGENCE[0]))]
    lines = ["| oracle setting | theta_J | u_tip | run |", "|---|---|---|---|"]
    for item in CONVERGENCE[1:]:
        r = res[("convergence", *_conv_key(item))]
        lines.append(f"| {item[0]} | {_fmt(percent_of_peak(r['theta_J'], ref['theta_J']))} | "
                     f"{_fmt(percent_of_peak(r['u_tip'], ref['u_tip']))} | "
                     f"{r['seconds']:.0f} s |")
    lines.append(f"| ({CONVERGENCE[0][0]}) | - | - | {ref['seconds']:.0f} s |")
    return "\n".join(lines)


def _conv_key(item):
    _, kw, rtol, asc = item
    return (tuple(sorted(kw.items())), rtol, asc, CONV_CASE, CONV_DURATION)


def _replace_block(text, name, body):
    begin, end = f"<!-- BEGIN {name} -->", f"<!-- END {name} -->"
    pat = re.compile(re.escape(begin) + ".*?" + re.escape(end), re.S)
    if not pat.search(text):
        raise SystemExit(f"{DOC}: no {begin} ... {end} block")
    return pat.sub(lambda _m: f"{begin}\n{body}\n{end}", text)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help="update docs/fidelity.md")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--convergence", action="store_true", help="also the oracle's convergence")
    ap.add_argument("--force", action="store_true",
                    help="go on even if flexarm.simulate disagrees with ArmModel.rhs")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()

    guard = _run_all([("guard", o) for o in fa.NONLINEARITIES], args.jobs)
    bad = [k[1] for k, r in guard.items() if r["ok"] and r["u"] > 1e-3]
    for option in bad:
        print(f"WARNING: flexarm.simulate and ArmModel.rhs disagree for {option!r} "
              f"({guard[('guard', option)]['u']:.3g} % of peak u_tip in 0.1 s): stale numba "
              "cache? rerun with NUMBA_CACHE_DIR set to an empty directory", file=sys.stderr)
    if bad and not args.force:
        raise SystemExit(2)

    jobs = [("spin_oracle",)]
    jobs += [("oracle", ci, b) for ci in range(len(TABLE_CASES))
             for b in ("exact", "small_slope")]
    jobs += [("oracle", ci, "exact") for ci in range(NP, len(CASES))]
    if args.convergence:
        jobs = [("convergence", *_conv_key(item)) for item in CONVERGENCE] + jobs
    jobs += [("flexarm", o, n, ci) for o in fa.NONLINEARITIES for n in N_MODES
             for ci in range(len(CASES))]
    jobs += [("spin_flexarm", o, n) for o in fa.NONLINEARITIES for n in (2, 4, 6)]
    res = _run_all(jobs, args.jobs)
    cost = {(o, n): measure_cost(o, n) for o in fa.NONLINEARITIES for n in N_MODES}

    blocks = {
        "fidelity-cases": cases_table(res),
        "fidelity-table": error_table(res),
        "fidelity-small-slope": error_table(res, "small_slope", (2, 6)),
        "fidelity-spin-up": spin_table(res, (2, 4, 6)),
        "fidelity-paper-cases": cases_table(res, range(NP, len(CASES))),
        "fidelity-paper": paper_table(res, cost),
    }
    if args.convergence:
        blocks["oracle-convergence"] = convergence_table(res)
    stamp = (f"_Generated by `examples/fidelity_table.py` with flexarm {fa.__version__}, "
             f"options {', '.join(fa.NONLINEARITIES)}; {time.perf_counter() - t0:.0f} s._")
    blocks["fidelity-stamp"] = stamp
    for name, body in blocks.items():
        print(f"\n## {name}\n\n{body}")
    if args.write:
        text = DOC.read_text()
        for name, body in blocks.items():
            text = _replace_block(text, name, body)
        DOC.write_text(text)
        print(f"\nwrote {DOC}", file=sys.stderr)


if __name__ == "__main__":
    main()
