"""One progress display for every long command (train, render, eval, experiment,
process-data, setup-metrics, reproduce).

On a terminal: a rich bar with the amount done of the total, the rate, the time left and a
short status text. Elsewhere (a log file, a batch job, a pipe): plain lines such as
``render test: 40/200 views (20 %), 3.1 views/s, ETA 52 s``, one each time another tenth of
the total is done or at least ``every_seconds`` have passed since the last line (or whenever
the caller asks, `update`'s ``line``), and a last line when it ends.

The amount is a count of ``unit`` (views, steps, …), or, with ``unit="min"``, seconds of a
time budget shown in minutes (``train: 3.2/10.0 min (32 %), ETA 6 min 48 s``): the time left
is then the budget's, at the rate the budget is being spent. Rate and time left count from
where the display started (``start``: a resumed run's steps or spent seconds).

A base utility (rich only), so any layer may report progress through it.

Example::

    with Progress("render test", total=len(views), unit="views") as bar:
        for v in views:
            ...
            bar.advance(info=f"view {v}")
    with Progress("train", total=600, unit="min", start=spent) as bar:   # a 10-minute budget
        bar.update(spent_seconds, info="step 438  loss 0.0123", line=True)
"""

from __future__ import annotations

import time

from rich.console import Console
from rich.progress import BarColumn, TaskProgressColumn, TextColumn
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
    """Count ``total`` of ``unit`` done under ``label`` (see the module docstring).

    ``console``: where to draw (default: a stderr console); ``enabled`` False shows nothing
    (e.g. ranks > 0 under torchrun); ``start``: the amount already done when it starts; the
    total may grow with `add_total`.
    """

    def __init__(
        self,
        label: str,
        total: float,
        unit: str = "items",
        console: Console | None = None,
        enabled: bool = True,
        every_seconds: float = EVERY_SECONDS,
        start: float = 0,
    ):
        self.label, self.unit, self.minutes = label, unit, unit == "min"
        self.total = total if self.minutes else int(total)
        self.done = self._first = self._last_done = start
        self.console = console or Console(stderr=True, highlight=False)
        self.enabled, self.every_seconds = enabled, every_seconds
        self.info = ""
        self._start = self._last_time = time.perf_counter()
        self._bar = None
        if enabled and self.console.is_terminal:
            self._bar = RichProgress(
                TextColumn("{task.description}"),
                BarColumn(),
                TextColumn("{task.fields[amount]}"),
                TaskProgressColumn(),
                TextColumn("{task.fields[rate]}"),
                TextColumn("{task.fields[eta]}"),
                TextColumn("{task.fields[info]}"),
                console=self.console,
                transient=False,
            )
            self._task = self._bar.add_task(
                label, total=self.total, completed=start, amount=self.amount(), rate="", eta="",
                info="",
            )  # fmt: skip
            self._bar.start()

    # -- counting ------------------------------------------------------------------------------
    def rate(self) -> float:
        """Amount per second since the display started (0 before any)."""
        elapsed = time.perf_counter() - self._start
        done = self.done - self._first
        return done / elapsed if elapsed > 0 and done > 0 else 0.0

    def amount(self) -> str:
        """``40/200 views``, or for a time budget ``3.2/10.0 min``."""
        if self.minutes:
            digits = 1 if self.total >= 60 else 2  # a budget under a minute: hundredths
            return f"{self.done / 60:.{digits}f}/{self.total / 60:.{digits}f} min"
        return f"{self.done}/{self.total} {self.unit}"

    def _rate_text(self) -> str:
        r = self.rate()
        if not r or self.minutes:  # a budget's rate is about 1 s/s: not worth showing
            return ""
        return f"{r:.2f} {self.unit}/s" if r < 10 else f"{r:.0f} {self.unit}/s"

    def eta_seconds(self) -> float | None:
        """Seconds left at the rate so far (None before the first item)."""
        r = self.rate()
        return (self.total - self.done) / r if r else None

    def add_total(self, n: int) -> None:
        """``n`` more items to do (e.g. the next setting's views)."""
        self.total += int(n)
        if self._bar is not None:
            self._bar.update(self._task, total=self.total)

    def advance(self, n: float = 1, info: str | None = None) -> None:
        """``n`` more done; ``info``: a short status shown beside the amount."""
        self.update(self.done + n, info)

    def update(self, done: float, info: str | None = None, line: bool = False) -> None:
        """``done`` in all (a step count, seconds of a budget); ``line``: off a terminal,
        write a plain line now (else one each tenth of the total or ``every_seconds``)."""
        self.done = min(done, self.total) if self.minutes else done
        if info is not None:
            self.info = info
        if not self.enabled:
            return
        if self._bar is not None:
            eta = self.eta_seconds()
            self._bar.update(
                self._task, completed=self.done, amount=self.amount(), rate=self._rate_text(),
                eta="" if eta is None else f"ETA {_duration(eta)}", info=self.info,
            )  # fmt: skip
            return
        now = time.perf_counter()
        step = max(1, int(self.total * FRACTION)) if not self.minutes else self.total * FRACTION
        if (
            line
            or self.done >= self.total
            or self.done - self._last_done >= step
            or now - self._last_time >= self.every_seconds
        ):
            self._line()

    def line(self) -> str:
        """The plain line describing where the work is."""
        pct = f" ({100 * self.done / self.total:.0f} %)" if self.total else ""
        eta = self.eta_seconds()
        parts = [f"{self.label}: {self.amount()}{pct}"]
        if self._rate_text():
            parts.append(self._rate_text())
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
