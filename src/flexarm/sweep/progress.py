"""Progress of a long batch of runs: tqdm's bar on a terminal, sparse plain lines otherwise.

On a terminal, tqdm draws the bar: redrawn at most ten times a second, fitted to the
terminal's width, with the rate and the time left.  When the stream is a file or a pipe
(CI logs, ``nohup``), tqdm has no line mode: it writes every redraw into one line of
carriage returns, or nothing at all with ``disable=None``.  So there a plain line is
written at each tenth of the work and at most every ``interval`` seconds, in tqdm's own
format (``docs/dependencies.md`` has the measurements behind this split).
"""

from __future__ import annotations

import sys
import time

from tqdm import tqdm

__all__ = ["Progress"]

#: a plain line: "sweep: 500/1000 (50%) 12.3run/s, ETA 00:40, 3 diverged"
LINE_FORMAT = "{desc}: {n_fmt}/{total_fmt} ({percentage:.0f}%) {rate_fmt}, ETA {remaining}{postfix}"


class Progress:
    """Count finished runs and show the count, rate and time left.

    Parameters
    ----------
    total : int
        Runs in the whole sweep.
    done : int
        Runs already finished before this session (a resumed sweep); they count towards
        the bar but not towards the rate.
    stream : file, optional
        Where to write (default ``sys.stderr``).
    tty : bool, optional
        Force the terminal (bar) or plain-line style; default: ``stream.isatty()``.
    interval : float
        Longest time between two plain lines, s.
    label : str
        Prefix of each line.
    """

    def __init__(self, total: int, done: int = 0, stream=None, tty: bool | None = None,
                 interval: float = 30.0, label: str = "sweep"):
        self.stream = sys.stderr if stream is None else stream
        if tty is None:
            isatty = getattr(self.stream, "isatty", None)
            tty = bool(isatty and isatty())
        self.tty = tty
        self.total = int(total)
        self.done = int(done)
        self.initial = int(done)
        self.interval = float(interval)
        self.label = label
        self.counts: dict[str, int] = {}
        self._t_first: float | None = None
        self._t_last = time.monotonic()
        self._last_line = self._t_last
        self._last_decile = self._decile()
        self._bar = None
        if tty:
            self._bar = tqdm(total=self.total, initial=self.done, file=self.stream,
                             desc=label, unit="run", mininterval=0.1, dynamic_ncols=True)

    def _decile(self) -> int:
        return (10 * self.done) // self.total if self.total else 10

    @property
    def rate(self) -> float | None:
        """Runs per second in this session (None before the second run).

        Counted from the first finished run, not from the start: the start-up of the
        workers (imports, loading compiled code) would otherwise make early ETAs far too
        long.
        """
        n = self.done - self.initial - 1
        if n < 1 or self._t_first is None:
            return None
        elapsed = self._t_last - self._t_first
        return n / elapsed if elapsed > 0 else None

    def _bad(self) -> str:
        return ", ".join(f"{n} {k}" for k, n in sorted(self.counts.items()) if k != "ok")

    def update(self, status: str = "ok", n: int = 1) -> None:
        """Count ``n`` more finished runs with this status and redraw if it is time."""
        self.done += n
        self.counts[status] = self.counts.get(status, 0) + n
        now = time.monotonic()
        if self._t_first is None:
            self._t_first = now
        self._t_last = now
        if self._bar is not None:
            if status != "ok":
                self._bar.set_postfix_str(self._bad(), refresh=False)
            self._bar.update(n)
            return
        decile = self._decile()
        if decile > self._last_decile or now - self._last_line >= self.interval:
            self._line(now)
        self._last_decile = decile

    def _line(self, now: float) -> None:
        rate = self.rate
        # elapsed 0 makes tqdm print "?" rather than a rate of its own from the start
        elapsed = (self._t_last - self._t_first) if rate else 0.0
        text = tqdm.format_meter(self.done, self.total, elapsed, prefix=self.label,
                                 unit="run", rate=rate, postfix=self._bad() or None,
                                 bar_format=LINE_FORMAT, initial=self.initial)
        self.stream.write(text + "\n")
        self.stream.flush()
        self._last_line = now

    def close(self) -> None:
        """Finish the bar (newline) or write the last plain line."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        elif self._last_decile < 10 or self.done == self.initial:
            self._line(time.monotonic())
