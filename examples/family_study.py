"""The rig controller across a family of arms and tasks (issue 21): every case of
:func:`flexarm.reproduce.family.family_cases`, designed on its own arm and checked
against the targets, one line each (the table of docs/rig.md, "Any arm, any task").

    python examples/family_study.py [--seed S] [--n N] [--json FILE]
"""

from __future__ import annotations

import argparse
import json

from flexarm.reproduce.family import family_cases, run_case


def fmt(v):
    return f"{v:.3g}" if isinstance(v, float) else v


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=21)
    ap.add_argument("--n", type=int, default=12, help="seeded draws after the fixed rows")
    ap.add_argument("--json", help="write every result to this file")
    args = ap.parse_args(argv)
    out = []
    for case in family_cases(args.seed, args.n):
        r = run_case(case)
        arm = ", ".join(f"{k} {fmt(v)}" for k, v in case.arm.items()) or "Table I"
        plants = "; ".join(f"{m}: " + ", ".join(f"{k} {fmt(v)}" for k, v in row.items()
                                                if k != "status")
                           for m, row in r.get("plants", {}).items())
        print(f"{case.name} | {arm} | {case.task.kind} | {r['status']} | "
              f"{r['design_s']:.1f} s | {r.get('feedback', '')} | "
              f"{plants or r.get('reason', '')}", flush=True)
        out.append({"name": case.name, "arm": case.arm, "task": repr(case.task),
                    **{k: v for k, v in r.items()}})
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1, default=str)


if __name__ == "__main__":
    main()
