"""Progress of a long batch of runs: a redrawn bar on a terminal, sparse lines otherwise.

On a terminal the bar is redrawn in place (at most ten times a second, so that drawing
never costs a measurable share of a fast sweep).  When the stream is a file or a pipe
(CI logs, ``nohup``) a redrawn bar would leave thousands of carriage-return fragments, so
a plain line is written at each tenth of the work and at most every ``interval`` seconds.
"""

from __future__ import annotations

import sys
import time

__all__ = ["Progress", "format_duration"]


def format_duration(seconds: float | None) -> str:
    """``seconds`` as ``h:mm:ss`` or ``m:ss`` (``--:--`` when unknown)."""
    if seconds is None or seconds != seconds or seconds == float("inf"):
        return "--:--"
    s = int(round(seconds))
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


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
        self.start = time.monotonic()
        self._t_first: float | None = None
        self._t_last = self.start
        self._last_draw = -1.0
        self._last_line = self.start
        self._last_decile = self._decile()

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

    @property
    def eta(self) -> float | None:
        """Seconds left at the current rate."""
        r = self.rate
        return (self.total - self.done) / r if r else None

    def _text(self) -> str:
        r = self.rate
        rate = f"{r:.3g} runs/s" if r else "-- runs/s"
        pct = 100.0 * self.done / self.total if self.total else 100.0
        bad = ", ".join(f"{n} {k}" for k, n in sorted(self.counts.items()) if k != "ok")
        return (f"{self.done}/{self.total} ({pct:.0f}%) {rate}, ETA {format_duration(self.eta)}"
                + (f", {bad}" if bad else ""))

    def update(self, status: str = "ok", n: int = 1) -> None:
        """Count ``n`` more finished runs with this status and redraw if it is time."""
        self.done += n
        self.counts[status] = self.counts.get(status, 0) + n
        now = time.monotonic()
        if self._t_first is None:
            self._t_first = now
        self._t_last = now
        if self.tty:
            if now - self._last_draw >= 0.1 or self.done >= self.total:
                self._draw()
                self._last_draw = now
        else:
            decile = self._decile()
            if decile > self._last_decile or now - self._last_line >= self.interval:
                self._line(now)
            self._last_decile = decile

    def _draw(self) -> None:
        width = 24
        filled = (width * self.done) // self.total if self.total else width
        bar = "#" * filled + "-" * (width - filled)
        self.stream.write(f"\r{self.label} [{bar}] {self._text()}\x1b[K")
        self.stream.flush()

    def _line(self, now: float) -> None:
        self.stream.write(f"{self.label}: {self._text()}\n")
        self.stream.flush()
        self._last_line = now

    def close(self) -> None:
        """Finish the bar (newline) or write the last plain line."""
        if self.tty:
            self._draw()
            self.stream.write("\n")
            self.stream.flush()
        elif self._last_decile < 10 or self.done == self.initial:
            self._line(time.monotonic())
