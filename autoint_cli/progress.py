"""One progress display for long commands (render, eval, setup-metrics, reproduce).

On a terminal: a rich bar with the count done of the total, the rate, the time left and a short
status text. Elsewhere (a log file, a batch job, a pipe): plain lines such as
``render test: 40/200 views (20 %), 3.1 views/s, ETA 52 s``, one each time another tenth of
the total is done or at least ``every_seconds`` have passed since the last line, and a last
line when it ends.

A base utility (rich only), so any layer may report progress through it.

Example::

    with Progress("render test", total=len(views), unit="views") as bar:
        for v in views:
            ...
            bar.advance(info=f"view {v}")
"""

from __future__ import annotations

import time

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    TaskProgressColumn,
    TextColumn,
    TimeRemainingColumn,
)
from rich.progress import Progress as RichProgress

EVERY_SECONDS = 5.0  # plain lines: at least this often while work is done
FRACTION = 0.1  # ... and each time another tenth is done


def _duration(seconds: float) -> str:
    seconds = max(0.0, seconds)
    if seconds < 60:
        return f"{seconds:.0f} s"
    if seconds < 3600:
        return f"{seconds // 60:.0f} min {seconds % 60:02.0f} s"
    return f"{seconds // 3600:.0f} h {seconds % 3600 // 60:02.0f} min"


class Progress:
    """Count ``total`` items of ``unit`` done under ``label`` (see the module docstring).

    ``console``: where to draw (default: a stderr console); ``enabled`` False shows nothing
    (e.g. ranks > 0 under torchrun). The total may grow with `add_total`.
    """

    def __init__(
        self,
        label: str,
        total: int,
        unit: str = "items",
        console: Console | None = None,
        enabled: bool = True,
        every_seconds: float = EVERY_SECONDS,
    ):
        self.label, self.total, self.unit, self.done = label, int(total), unit, 0
        self.console = console or Console(stderr=True, highlight=False)
        self.enabled, self.every_seconds = enabled, every_seconds
        self.info = ""
        self._start = self._last_time = time.perf_counter()
        self._last_done = 0
        self._bar = None
        if enabled and self.console.is_terminal:
            self._bar = RichProgress(
                TextColumn("{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn(unit),
                TaskProgressColumn(),
                TextColumn("{task.fields[rate]}"),
                TimeRemainingColumn(),
                TextColumn("{task.fields[info]}"),
                console=self.console,
                transient=False,
            )
            self._task = self._bar.add_task(label, total=self.total, rate="", info="")
            self._bar.start()

    # -- counting ------------------------------------------------------------------------------
    def rate(self) -> float:
        """Items per second so far (0 before the first)."""
        elapsed = time.perf_counter() - self._start
        return self.done / elapsed if elapsed > 0 and self.done else 0.0

    def eta_seconds(self) -> float | None:
        """Seconds left at the rate so far (None before the first item)."""
        r = self.rate()
        return (self.total - self.done) / r if r else None

    def add_total(self, n: int) -> None:
        """``n`` more items to do (e.g. the next setting's views)."""
        self.total += int(n)
        if self._bar is not None:
            self._bar.update(self._task, total=self.total)

    def advance(self, n: int = 1, info: str | None = None) -> None:
        """``n`` more items done; ``info``: a short status shown beside the count."""
        self.done += n
        if info is not None:
            self.info = info
        if not self.enabled:
            return
        if self._bar is not None:
            r = self.rate()
            rate = f"{r:.2f} {self.unit}/s" if r < 10 else f"{r:.0f} {self.unit}/s"
            self._bar.update(self._task, completed=self.done, rate=rate, info=self.info)
            return
        now = time.perf_counter()
        step = max(1, int(self.total * FRACTION))
        if (
            self.done >= self.total
            or self.done - self._last_done >= step
            or now - self._last_time >= self.every_seconds
        ):
            self._line()

    def line(self) -> str:
        """The plain line describing where the work is."""
        pct = f" ({100 * self.done / self.total:.0f} %)" if self.total else ""
        r = self.rate()
        eta = self.eta_seconds()
        parts = [f"{self.label}: {self.done}/{self.total} {self.unit}{pct}"]
        if r:
            parts.append(f"{r:.2f} {self.unit}/s" if r < 10 else f"{r:.0f} {self.unit}/s")
        if eta is not None and self.done < self.total:
            parts.append(f"ETA {_duration(eta)}")
        elif self.done >= self.total:
            parts.append(f"done in {_duration(time.perf_counter() - self._start)}")
        return ", ".join(parts) + (f" — {self.info}" if self.info else "")

    def _line(self) -> None:
        self._last_done, self._last_time = self.done, time.perf_counter()
        self.console.print(self.line(), markup=False, highlight=False, soft_wrap=True)

    def print(self, text: str) -> None:
        """A message above the bar (or one more plain line)."""
        if self.enabled:
            self.console.print(text, markup=False, highlight=False, soft_wrap=True)

    # -- ending --------------------------------------------------------------------------------
    def close(self, final: bool = True) -> None:
        """Stop the bar; a plain display writes its last line if it has not yet (``final``;
        not when the work failed: its error says what happened)."""
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.stop()
            self._bar = None
        elif final and (self._last_done != self.done or self.done == 0):
            self._line()
        self.enabled = False

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, exc_type, *exc) -> None:
        self.close(final=exc_type is None)


def quiet() -> Progress:
    """A `Progress` that shows nothing (for callers that pass none)."""
    return Progress("", 0, enabled=False, console=Console(file=_Null()))


class _Null:
    def write(self, _):
        return 0

    def flush(self):
        pass
