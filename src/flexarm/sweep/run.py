"""Running a sweep: each point in a worker, each result stored as it finishes, resumable.

See :mod:`flexarm.sweep.plan` for what a sweep is and the folder it writes.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from ..errors import ConfigError, FlexarmError
from .plan import PLAN_NAME, SweepDefinition, SweepPlan

__all__ = ["run_point", "run_sweep", "SweepOutcome", "make_backend"]


# --- one point (runs in a worker) ---------------------------------------------------------

def run_point(job: dict) -> dict:
    """Resolve, build and simulate one point; never raises.

    Returns
    -------
    dict
        ``status`` ('ok', 'diverged' or 'error'), ``error`` (the divergence or error
        message, None if ok), ``metrics`` (:func:`flexarm.sim.run_metrics` plus
        ``substeps``; empty on error) and ``elapsed_s``.
    """
    t0 = time.perf_counter()
    try:
        from ..scenario import build, resolve

        settings = resolve(job["raw"], Path(job["base_dir"]))
        sc = build(settings)
        res = sc.run()
        metrics = sc.metrics(res)
        status = metrics["status"]
        error = None if status == "ok" else metrics.get("message")
    except FlexarmError as exc:
        status, error, metrics = "error", str(exc), {}
    except Exception as exc:  # a failing run is a result of the sweep, not its end
        status, error, metrics = "error", f"{type(exc).__name__}: {exc}", {}
    return {"index": job["index"], "status": status, "error": error, "metrics": metrics,
            "elapsed_s": time.perf_counter() - t0}


# --- the sweep ----------------------------------------------------------------------------

@dataclass
class SweepOutcome:
    """What :func:`run_sweep` did."""

    out_dir: Path
    n_points: int
    counts: dict
    ran: int
    elapsed_s: float
    backend: str
    summary: Path | None = None

    @property
    def complete(self) -> bool:
        return sum(self.counts.values()) == self.n_points


def _load_plan_file(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
        SweepDefinition.from_dict(data["definition"])
        return data
    except (ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"{path} is not a flexarm sweep plan ({exc}); choose another "
                          "--out") from None


def _adopt(plan: SweepPlan, stored: dict, path: Path) -> SweepPlan:
    """Check that ``stored`` is the plan of the same sweep, and take its values."""
    old = SweepDefinition.from_dict(stored["definition"])
    if old.hash != plan.hash:
        diff = ", ".join(plan.definition.differences(old)) or "its definition"
        raise ConfigError(f"{path.parent} holds another sweep: {diff} differ(s) from this "
                          "command; resume with the same scenario and options, or choose "
                          "another --out")
    # the stored draws are what the finished rows were run with (numpy does not promise
    # the same stream from a seed across versions)
    plan.axes = stored["axes"]
    plan.draws = stored["draws"]
    plan.integer_keys = set(stored.get("integer_keys", plan.integer_keys))
    return plan


def _check_folder(plan: SweepPlan, out: Path, resume: bool) -> tuple[SweepPlan, bool]:
    """Check that ``out`` may take this sweep; the plan to run and whether it is new."""
    from .store import STORE_NAME

    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {str(out)!r} is a file, not a folder")
    plan_path = out / PLAN_NAME
    if plan_path.exists():
        if not resume:
            raise ConfigError(f"{out} already holds a sweep; add --resume to finish it, or "
                              "choose another --out")
        return _adopt(plan, _load_plan_file(plan_path), plan_path), False
    if (out / STORE_NAME).exists():
        raise ConfigError(f"{out / STORE_NAME} exists without its {PLAN_NAME}; choose another "
                          "--out")
    return plan, True


def make_backend(workers: int | None = None, scheduler: str | None = None):
    """The executor: Dask at ``scheduler``, else ``workers`` local processes (0: in-process)."""
    from .execute import DaskCluster, InProcess, LocalPool, default_workers

    if scheduler is not None:
        if workers is not None:
            raise ConfigError("--workers is for local workers; the Dask cluster at --scheduler "
                              "has its own (start more with dask worker)")
        return DaskCluster(scheduler)
    if workers is None:
        workers = default_workers()
    if workers < 0:
        raise ConfigError(f"--workers = {workers} is out of range: must be >= 0 "
                          "(0 runs in this process)")
    return InProcess() if workers == 0 else LocalPool(workers)


def run_sweep(plan: SweepPlan, out_dir, workers: int | None = None,
              scheduler: str | None = None, resume: bool = False, stream=None,
              tty: bool | None = None, summary: bool = True) -> SweepOutcome:
    """Run the points of ``plan`` that have no row yet, storing each as it finishes.

    Parameters
    ----------
    plan : SweepPlan
    out_dir : path
        The sweep's folder; it must not hold another sweep (``--resume`` continues the
        same one).
    workers : int, optional
        Local worker processes (default: one per CPU; 0 runs in this process).
    scheduler : str, optional
        Address of a Dask scheduler (``tcp://host:8786``) to run on instead.
    resume : bool
        Continue the sweep in ``out_dir``; it must have the same definition.
    stream, tty
        Progress output (default stderr, bar if it is a terminal).
    summary : bool
        Write ``summary.md``, plots, ``results.csv`` and the worst cases when done.

    Nothing is written to ``out_dir`` before the definition, the folder and the
    executor have been checked.
    """
    from ..io.files import write_json
    from .store import STORE_NAME, FolderLock, Store

    stream = sys.stderr if stream is None else stream
    out = Path(out_dir)
    plan, _ = _check_folder(plan, out, resume)  # before anything is started or written
    backend = make_backend(workers, scheduler)
    try:
        backend.check()
        out.mkdir(parents=True, exist_ok=True)
        with FolderLock(out):
            # again under the lock: another sweep may have started here in the meantime
            plan, fresh = _check_folder(plan, out, resume)
            if fresh:
                # the plan goes first and atomically: a row always has its definition
                write_json(out / PLAN_NAME, plan.to_json())
            t0 = time.monotonic()
            with Store(out / STORE_NAME, plan.hash) as store:
                done = store.done()
                todo = [i for i in range(plan.n_points) if i not in done]
                ran = _execute(plan, store, backend, todo, len(done), stream, tty)
                rows = store.rows()
            counts: dict = {}
            for r in rows:
                counts[r.status] = counts.get(r.status, 0) + 1
            outcome = SweepOutcome(out, plan.n_points, counts, ran, time.monotonic() - t0,
                                   backend.name)
            if summary:
                from .summary import write_summary

                outcome.summary = write_summary(plan, rows, out)
    finally:
        backend.close()
    return outcome


def _execute(plan, store, backend, todo, n_done, stream, tty) -> int:
    from .progress import Progress

    progress = Progress(plan.n_points, n_done, stream, tty)
    ran = 0

    def on_result(i, r):
        nonlocal ran
        store.add(i, plan.params(i), r["status"], r["error"], r["metrics"], r["elapsed_s"])
        ran += 1
        progress.update(r["status"])

    def on_failure(i, message):
        nonlocal ran
        store.add(i, plan.params(i), "error", message, {}, None)
        ran += 1
        progress.update("error")

    try:
        if todo:
            backend.run(run_point, todo, plan.job, on_result, on_failure,
                        label=f"flexarm-sweep-{plan.hash[:16]}")
    except KeyboardInterrupt:
        progress.close()
        stream.write(f"{progress.done} of {plan.n_points} points are stored; run the same "
                     "command with --resume to finish\n")
        raise
    except BaseException:
        progress.close()
        raise
    progress.close()
    return ran
