"""The report of a finished sweep: summary.md, plots, results.csv and the worst cases.

Each worst case is written as a complete scenario (``worst/case_K.toml``, K the point
index) with every setting resolved: the plant's varied arm and the controller's
``controller.model`` both appear explicitly, so ``flexarm simulate`` on it reruns
exactly that point.  The controller's model is the nominal one, or with ``--redesign``
the one the point's own scenario resolves to (its arm, with the scenario's explicit
``[controller.model]`` keys).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from ..io.files import atomic_path, write_text

__all__ = ["METRICS", "metric_value", "write_summary", "case_scenario"]

#: (key in run_metrics, label) of the metrics a sweep summarises; dotted = nested
METRICS = (
    ("max_abs_error_deg", "max |e| [deg]"),
    ("rms_error_deg", "rms e [deg]"),
    ("max_abs_torque_Nm", r"max |$\tau_M$| [N m]"),
    ("torque_tv_per_s", "torque TV [N m/s]"),
    ("max_abs_tip_mm", "max |u_tip| [mm]"),
    ("tip_vibration_mm", "tip vibration [mm]"),
    ("residual_tip_mm", "residual tip [mm]"),
    ("hub_error_deg", "hub error after the move [deg]"),
)
_WORST_BAD = 10  # diverged / failed runs written out as worst cases


def metric_value(metrics: dict, name: str) -> float | None:
    """The value of a (dotted) metric, or None if absent or not a finite number."""
    v = metrics
    for part in name.split("."):
        if not isinstance(v, dict) or part not in v:
            return None
        v = v[part]
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        return None
    return float(v)


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, int):
        return str(v)
    return f"{v:.4g}"


def _cell(text: str) -> str:
    """Text for a markdown table cell (a bare | would end the cell)."""
    return text.replace("|", "\\|").replace("\n", " ")


def _params_text(params: dict) -> str:
    return ", ".join(f"{k} = {_fmt(v)}" for k, v in params.items())


def case_scenario(plan, params: dict, index: int) -> str:
    """The ready-to-run scenario TOML of one point (raises if it cannot be resolved)."""
    from ..io.tomlfile import dumps_toml
    from ..scenario import build, resolve

    settings = resolve(plan.point_raw(params), plan.base_dir)
    build(settings)  # fills in the designed gains, so the file needs no design step
    title = settings.get("title") or plan.scenario_path.stem
    settings["title"] = f"{title} (sweep point {index})"
    how = ("The controller was designed afresh on this point's arm and task "
           "([controller.model])." if plan.redesign else
           "The plant takes these values; the controller keeps its model, [controller.model].")
    settings["description"] = f"point {index} of a flexarm sweep: {_params_text(params)}. {how}"
    head = (f"# Sweep point {index} of {plan.scenario_path.name}: {_params_text(params)}\n"
            "# every setting resolved; run it with: flexarm simulate THIS_FILE --out DIR\n")
    return head + dumps_toml(settings) + "\n"


def _write_csv(path: Path, plan, rows) -> None:
    keys = plan.keys
    names = [m for m, _ in METRICS]
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["index", "status", *keys, *names, "error"])
        for r in rows:
            vals = [metric_value(r.metrics, m) for m in names]
            w.writerow([r.index, r.status, *(r.params.get(k) for k in keys),
                        *("" if v is None else repr(v) for v in vals), r.error or ""])


def _grid(n: int):
    import matplotlib.pyplot as plt

    cols = min(3, n)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.2 * rows), squeeze=False)
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    return fig, axes.ravel()[:n]


def _scatter(path: Path, key: str, rows, present) -> None:
    from ..io.plotting import save

    fig, axes = _grid(len(present))
    ok = [r for r in rows if r.status == "ok"]
    bad = [r for r in rows if r.status != "ok"]
    for ax, (name, label) in zip(axes, present, strict=True):
        pts = [(r.params[key], metric_value(r.metrics, name)) for r in ok]
        pts = [(x, y) for x, y in pts if y is not None]
        if pts:
            x, y = np.array(pts).T
            ax.plot(x, y, ".", ms=4, alpha=0.7)
        if bad:
            # runs that did not finish have no metric: mark where they are along the
            # parameter axis, at the top edge
            top = ax.get_ylim()[1]
            for status, style, color in (("diverged", "x", "tab:red"),
                                         ("error", "^", "tab:gray")):
                xs = [r.params[key] for r in bad if r.status == status]
                if xs:
                    ax.plot(xs, [top] * len(xs), style, color=color, ms=6, clip_on=False,
                            label=status)
            ax.legend(loc="best", fontsize=7)
        ax.set_xlabel(key)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    fig.suptitle(f"metrics against {key} ({len(ok)} ok, {len(bad)} diverged or failed)",
                 fontsize=10)
    fig.tight_layout()
    save(fig, path)


def _histograms(path: Path, rows, present) -> None:
    from ..io.plotting import save

    fig, axes = _grid(len(present))
    for ax, (name, label) in zip(axes, present, strict=True):
        v = [metric_value(r.metrics, name) for r in rows if r.status == "ok"]
        v = np.array([x for x in v if x is not None])
        if v.size:
            ax.hist(v, bins=min(50, max(5, int(np.sqrt(v.size)))), color="tab:blue", alpha=0.8)
        ax.set_xlabel(label)
        ax.set_ylabel("runs")
        ax.grid(alpha=0.3)
    fig.suptitle(f"Monte Carlo distribution of the metrics ({sum(r.status == 'ok' for r in rows)}"
                 " ok runs)", fontsize=10)
    fig.tight_layout()
    save(fig, path)


def _worst(rows, present) -> dict[int, list[str]]:
    """Point index -> why it is a worst case (largest of a metric, or diverged)."""
    cases: dict[int, list[str]] = {}
    ok = [r for r in rows if r.status == "ok"]
    for name, _ in present:
        vals = [(metric_value(r.metrics, name), r.index) for r in ok]
        vals = [(v, i) for v, i in vals if v is not None]
        # a metric that is the same in every run (the tip of a rigid plant) has no worst
        if vals and max(vals)[0] - min(vals)[0] > 1e-9 * max(1.0, abs(max(vals)[0])):
            v, i = max(vals)
            cases.setdefault(i, []).append(f"largest {name} = {v:.4g}")
    # diverged runs are reproducible scenarios; failed ones (a value the schema refuses,
    # a failed design) have none, and are listed with their messages instead
    for r in [r for r in rows if r.status == "diverged"][:_WORST_BAD]:
        cases.setdefault(r.index, []).append(r.error or "diverged")
    return dict(sorted(cases.items()))


def _how(plan) -> list[str]:
    d = plan.definition
    out = [f"| `{v.key}` | grid, {v.n} values from {v.lo:g} to {v.hi:g} |" for v in d.vary]
    for s in d.sample:
        law = f"uniform({s.a:g}, {s.b:g})" if s.dist == "uniform" else \
            f"normal(mean {s.a:g}, sd {s.b:g})"
        out.append(f"| `{s.key}` | Monte Carlo, {law} |")
    return out


def _design_text(plan) -> str:
    """How the controller was designed at the points (nominal, or redesigned at each)."""
    if plan.redesign:
        return ("The controller was redesigned at every point (`--redesign`), on that point's "
                "arm and task: `controller.model` follows the varied `arm.*` values, except "
                "the keys the scenario sets under `[controller.model]`.")
    return ("The plant takes the varied `arm.*` values; the controller keeps the nominal "
            "model (`controller.model`).")


def write_summary(plan, rows, out_dir) -> Path:
    """Write ``summary.md``, ``plots/``, ``results.csv`` and ``worst/`` into ``out_dir``.

    Parameters
    ----------
    plan : flexarm.sweep.SweepPlan
    rows : list of flexarm.sweep.store.Row
    out_dir : path

    Returns
    -------
    Path
        The summary file.
    """
    out = Path(out_dir)
    _write_csv(out / "results.csv", plan, rows)
    ok = [r for r in rows if r.status == "ok"]
    present = [(m, lab) for m, lab in METRICS
               if any(metric_value(r.metrics, m) is not None for r in ok)]
    d = plan.definition
    lines = [f"# Sweep of {plan.scenario_path.name}", ""]
    shape = " x ".join(str(v.n) for v in d.vary)
    parts = ([f"grid {shape}"] if d.vary else []) + \
        ([f"{d.samples} Monte Carlo draws (seed {d.seed})"] if d.sample else [])
    lines += [f"{plan.n_points} points ({', and at each grid point '.join(parts)}); "
              f"{len(rows)} stored in `results.sqlite` (also `results.csv`). "
              f"Definition hash `{plan.hash[:12]}`.", "",
              _design_text(plan), "",
              "| setting | varied as |", "| --- | --- |", *_how(plan), ""]
    counts = {s: sum(r.status == s for r in rows) for s in ("ok", "diverged", "error")}
    lines += ["| status | runs |", "| --- | ---: |",
              *(f"| {s} | {n} |" for s, n in counts.items()), ""]
    if present:
        lines += ["## Metrics of the runs that finished", "",
                  "| metric | runs | min | median | 95 % | max | mean | sd |",
                  "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
        for name, _ in present:
            v = np.array([x for x in (metric_value(r.metrics, name) for r in ok)
                          if x is not None])
            lines.append(f"| `{name}` | {v.size} | {_fmt(v.min())} | {_fmt(np.median(v))} | "
                         f"{_fmt(np.percentile(v, 95))} | {_fmt(v.max())} | {_fmt(v.mean())} | "
                         f"{_fmt(v.std(ddof=1) if v.size > 1 else 0.0)} |")
        lines.append("")
        lines += ["## Metrics against each varied setting", "",
                  "Runs that did not finish have no metrics; they are marked along the top "
                  "of each panel (red crosses: diverged, grey triangles: failed).", ""]
        for key in plan.keys:
            name = f"plots/scatter_{key}.png"
            _scatter(out / name, key, rows, present)
            lines += [f"![metrics against {key}]({name})", ""]
        if plan.monte_carlo:
            _histograms(out / "plots/histograms.png", rows, present)
            lines += ["## Distributions (Monte Carlo)", "",
                      "![histograms of the metrics](plots/histograms.png)", ""]
    lines += _worst_section(plan, rows, present, out)
    errors: dict[str, list[int]] = {}
    for r in rows:
        if r.status == "error":
            errors.setdefault(r.error or "error", []).append(r.index)
    if errors:
        lines += ["## Runs that failed", "", "| runs | points | message |",
                  "| ---: | --- | --- |"]
        for msg, idx in sorted(errors.items(), key=lambda kv: -len(kv[1]))[:10]:
            pts = ", ".join(map(str, idx[:5])) + (", ..." if len(idx) > 5 else "")
            lines.append(f"| {len(idx)} | {pts} | {_cell(msg)} |")
        if len(errors) > 10:
            lines.append(f"\n{len(errors) - 10} more messages; `results.csv` has them all.")
        lines.append("")
    path = out / "summary.md"
    write_text(path, "\n".join(lines))
    return path


def _worst_section(plan, rows, present, out: Path) -> list[str]:
    cases = _worst(rows, present)
    by_index = {r.index: r for r in rows}
    folder = out / "worst"
    folder.mkdir(exist_ok=True)
    for old in folder.glob("case_*.toml"):  # cases of an earlier summary of this sweep
        k = old.stem[len("case_"):]
        if not (k.isdigit() and int(k) in cases):
            old.unlink()
    lines = ["## Worst cases", "",
             "Each case is a complete scenario: rerun it with "
             "`flexarm simulate worst/case_K.toml --out case_K`.", "",
             "| point | why | parameters | status | scenario |", "| ---: | --- | --- | --- | --- |"]
    for i, why in cases.items():
        r = by_index[i]
        try:
            text = case_scenario(plan, r.params, i)
        except Exception as exc:  # a point whose values the schema refuses has no scenario
            link = f"none ({type(exc).__name__}: {exc})"
        else:
            write_text(folder / f"case_{i}.toml", text)
            link = f"[worst/case_{i}.toml](worst/case_{i}.toml)"
        lines.append(f"| {i} | {_cell('; '.join(why))} | {_params_text(r.params)} | "
                     f"{r.status} | {_cell(link)} |")
    bad = sum(r.status == "diverged" for r in rows)
    if bad > _WORST_BAD:
        lines += ["", f"{bad - _WORST_BAD} more runs diverged; `results.csv` lists them all."]
    return lines + [""]
