"""Where the runs of a sweep execute: in this process, in local worker processes, or on Dask.

Each backend's ``run`` takes a worker function ``fn(job) -> dict``, the point indices
still to run, a ``make_job(index)`` that builds the (small, picklable) job of a point and
a ``label`` naming the sweep (Dask shows it in its task keys).  It calls
``on_result(index, result)`` in this process as each run finishes, in whatever order they
finish, and ``on_failure(index, message)`` when a run could not return a result at all
(its worker process died).  Only this process ever sees the results, so only it writes
the store.

Jobs are handed out a few at a time rather than all at once, so a sweep of a million
points holds only a few jobs in memory and a killed sweep has little work in flight.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import multiprocessing
import os
import signal
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

from ..errors import FlexarmError

__all__ = ["InProcess", "LocalPool", "DaskCluster", "default_workers"]

DIED = ("the worker process running this point died (killed by a signal, out of memory or "
        "a crash in compiled code); run its scenario alone with flexarm simulate to see why")


def default_workers() -> int:
    """The CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


class InProcess:
    """Run every point in this process, one after another (for debugging and profiling)."""

    name = "in-process"
    workers = 1

    def check(self) -> None:
        pass

    def run(self, fn, indices, make_job, on_result, on_failure, label="") -> None:
        for i in indices:
            on_result(i, fn(make_job(i)))

    def close(self) -> None:
        pass


# Each worker is one of W processes on W cores, so its BLAS must be single-threaded: the
# model build calls LAPACK, and OpenBLAS's spinning threads, two per process on two
# cores, made 2 workers slower than 1.  (Dask's nanny sets the same variables.)
_ONE_THREAD = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
               "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")


@contextlib.contextmanager
def _single_threaded_children():
    """Set the unset BLAS thread variables while workers are spawned (they inherit them)."""
    added = [k for k in _ONE_THREAD if k not in os.environ]
    for k in added:
        os.environ[k] = "1"
    try:
        yield
    finally:
        for k in added:
            os.environ.pop(k, None)


def _watch_parent(parent_pid: int) -> None:
    # A worker whose sweep was killed (SIGKILL leaves no chance to clean up) would keep
    # waiting for jobs forever: exit as soon as the parent is gone.
    while True:
        time.sleep(0.5)
        if os.getppid() != parent_pid:
            os._exit(1)


def _init_worker(parent_pid: int) -> None:
    # Ctrl-C goes to the whole process group; only the parent should react, so that the
    # workers do not print a traceback each.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True).start()


class LocalPool:
    """Local worker processes (``spawn``), each running one point at a time.

    ``spawn`` rather than ``fork``: a forked child would inherit the parent's open SQLite
    connection and any threads, which is unsafe; a spawned one starts clean and loads
    the numba kernels from their on-disk cache.

    When a worker dies, the points it may have been running are run again one at a time
    in a fresh pool: the point that kills its worker while running alone is recorded as
    an error, and the others get their results.
    """

    name = "local"

    def __init__(self, workers: int):
        if workers < 1:
            raise FlexarmError(f"--workers = {workers} is out of range: must be >= 1")
        self.workers = workers
        self._context = multiprocessing.get_context("spawn")

    def check(self) -> None:
        pass

    def _pool(self, workers: int) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(max_workers=workers, mp_context=self._context,
                                   initializer=_init_worker, initargs=(os.getpid(),))

    def run(self, fn, indices, make_job, on_result, on_failure, label="") -> None:
        with _single_threaded_children():
            self._run(fn, indices, make_job, on_result, on_failure)

    def _run(self, fn, indices, make_job, on_result, on_failure) -> None:
        pending = collections.deque(indices)
        suspects: collections.deque = collections.deque()
        while pending or suspects:
            alone = bool(suspects)
            queue = suspects if alone else pending
            workers = 1 if alone else min(self.workers, len(queue))
            # two jobs queued per worker keep each worker busy between results
            lost = self._epoch(fn, queue, make_job, workers, 1 if alone else 2 * workers,
                               on_result, on_failure)
            if lost and alone:
                on_failure(lost[0], DIED)
            elif lost:
                suspects.extend(sorted(lost))

    def _epoch(self, fn, queue, make_job, workers, limit, on_result, on_failure) -> list[int]:
        """Run jobs from ``queue`` until it is empty or the pool breaks.

        Returns the points that were in flight when the pool broke (empty if it did not).
        """
        pool = self._pool(workers)
        inflight: dict = {}
        try:
            while queue or inflight:
                while queue and len(inflight) < limit:
                    i = queue.popleft()
                    try:
                        inflight[pool.submit(fn, make_job(i))] = i
                    except BrokenProcessPool:  # a worker died since the last result
                        queue.appendleft(i)
                        return sorted(inflight.values())
                finished, _ = wait(inflight, return_when=FIRST_COMPLETED)
                broken = False
                for fut in finished:
                    try:
                        result = fut.result()
                    except BrokenProcessPool:
                        broken = True
                        continue
                    except Exception as exc:  # e.g. a result that cannot be pickled
                        on_failure(inflight.pop(fut), f"{type(exc).__name__}: {exc}")
                        continue
                    on_result(inflight.pop(fut), result)
                if broken:
                    return sorted(inflight.values())
            return []
        except BaseException:
            # interrupted: drop the queued jobs; running ones finish and are not stored
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        finally:
            pool.shutdown(wait=True)

    def close(self) -> None:
        pass


class DaskCluster:
    """An existing Dask distributed cluster, reached through its scheduler's address.

    The workers must have the same flexarm installed (``pip install 'flexarm[distributed]'``)
    and see any file a scenario names (torque or reference CSVs) at the same path.
    """

    name = "dask"

    def __init__(self, address: str, timeout: float = 10.0):
        try:
            import distributed
        except ImportError:
            raise FlexarmError("--scheduler needs Dask distributed: pip install "
                               "'flexarm[distributed]'") from None
        self._distributed = distributed
        self.address = address
        try:
            self.client = distributed.Client(address, timeout=timeout, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            raise FlexarmError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
        self.workers = 0

    def check(self, timeout: float = 60.0) -> None:
        """Wait for a worker and check that it can import flexarm."""
        from .._version import __version__

        try:
            self.client.wait_for_workers(1, timeout=timeout)
        except (TimeoutError, OSError):
            self.close()
            raise FlexarmError(f"no Dask worker joined the scheduler at {self.address} "
                               f"within {timeout:g} s; start one with dask worker "
                               f"{self.address}") from None
        info = self.client.scheduler_info()["workers"]
        self.workers = sum(w.get("nthreads", 1) for w in info.values()) or 1
        try:
            versions = self.client.run(_flexarm_version)
        except Exception as exc:  # flexarm is missing on a worker, or it cannot load it
            self.close()
            raise FlexarmError(f"the Dask workers cannot run flexarm ({type(exc).__name__}: "
                               f"{exc}); install it on every worker") from None
        bad = {w: v for w, v in versions.items() if v != __version__}
        if bad:
            self.close()
            w, v = next(iter(bad.items()))
            raise FlexarmError(f"the Dask worker {w} has flexarm {v}, this is "
                               f"{__version__}; install the same flexarm on every worker")

    def run(self, fn, indices, make_job, on_result, on_failure, label="flexarm") -> None:
        dd = self._distributed
        pending = collections.deque(indices)
        limit = max(16, 4 * self.workers)
        futures: dict = {}
        done = dd.as_completed(loop=self.client.loop)

        def submit():
            i = pending.popleft()
            # a key of our own makes each run recognisable on the Dask dashboard; the
            # same key always means the same computation (the definition hash is in it)
            fut = self.client.submit(fn, make_job(i), key=f"{label}-{i}", pure=False,
                                     retries=0)
            futures[fut.key] = i
            done.add(fut)

        try:
            while pending and len(futures) < limit:
                submit()
            for fut in done:
                i = futures.pop(fut.key)
                if fut.status == "finished":
                    on_result(i, fut.result())
                else:
                    try:
                        exc = fut.exception()
                    except (Exception, asyncio.CancelledError) as err:  # cancelled on the cluster
                        exc = err
                    name = type(exc).__name__
                    on_failure(i, DIED if name == "KilledWorker" else f"{name}: {exc}")
                fut.release()
                if pending:
                    submit()
        except BaseException:
            for fut in list(done.futures):
                fut.cancel()
            raise

    def close(self) -> None:
        self.client.close()


def _flexarm_version() -> str:
    from .._version import __version__

    return __version__
