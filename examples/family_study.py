"""The rig controller across a family of arms and tasks (issue 21): every case of
:func:`flexarm.reproduce.family.family_cases`, designed on its own arm and checked
against the targets, one line each (the table of docs/rig.md, "Any arm, any task").

    python examples/family_study.py [--seed S] [--n N] [--json FILE]
"""

from __future__ import annotations

import argparse
import json

from flexarm.reproduce.family import describe_arm, describe_task, family_cases, run_case


def fmt(v):
    return f"{v:.2g}" if isinstance(v, float) else v


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=21)
    ap.add_argument("--n", type=int, default=12, help="seeded draws after the fixed rows")
    ap.add_argument("--json", help="write every result to this file")
    args = ap.parse_args(argv)
    out = []
    print("| case | arm | task | feedback | design [s] | result | status |")
    print("|---|---|---|---|---|---|---|")
    for case in family_cases(args.seed, args.n):
        r = run_case(case)
        if r["status"] == "refused":
            result = r["reason"]
        else:
            result = "; ".join(f"{m}: " + ", ".join(f"{k} {fmt(v)}" for k, v in row.items()
                                                    if k not in ("status", "peak_Nm"))
                               for m, row in r["plants"].items())
        print(f"| {case.name} | {describe_arm(case.arm)} | {describe_task(case.task)} | "
              f"{r.get('feedback', '-')} | {r['design_s']:.1f} | {result} | "
              f"{r['status']} |", flush=True)
        out.append({"name": case.name, "arm": case.arm, "task": describe_task(case.task),
                    **r})
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1, default=str)


if __name__ == "__main__":
    main()
