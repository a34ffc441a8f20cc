"""Stop requests: how SIGTERM and SIGINT stop `autoint train` at a step boundary.

Vocabulary:

- **stop request**: the first SIGTERM or SIGINT. Training finishes its step, every rank agrees
  to stop at that boundary (`Trainer.fit`), rank 0 writes a checkpoint, and `Interrupted` is
  raised; `autoint train` then exits ``128 + signum`` (143 for SIGTERM, 130 for SIGINT), the
  code a shell gives a process killed by that signal, so a scheduler sees "stopped" and the
  run resumes bit-identically.
- **repeated SIGTERM**: still the one stop request. Schedulers and launchers send several: SLURM
  signals every process of a job step and torchrun forwards its own copy to each worker, so a
  worker under SLURM gets two or more SIGTERMs for one preemption.
- **second SIGINT**: a person pressing Ctrl-C again after a stop request (or after a SIGTERM)
  means "exit at once": `KeyboardInterrupt` now, no checkpoint. Under torchrun a worker runs in
  its own session, so a terminal's Ctrl-C reaches it once, as torchrun's forwarded copy.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

#: The signals that request a stop (SIGTERM: schedulers; SIGINT: Ctrl-C).
STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT)


class Interrupted(KeyboardInterrupt):
    """`Trainer.fit` stopped on a signal (``signum``) after checkpointing step ``step``."""

    def __init__(self, signum: int, step: int | None = None):
        super().__init__(signal.Signals(signum).name)
        self.signum, self.step = signum, step


@contextlib.contextmanager
def stop_requests() -> Iterator[list[int]]:
    """Yield a list holding the number of the signal that requested a stop (empty until one
    does); the training loop polls it between steps. Repeated SIGTERMs leave it as it is; a
    SIGINT after a stop request raises `KeyboardInterrupt` at once. The previous handlers
    come back on exit, except that after a SIGTERM stop SIGTERM stays ignored: the process is
    on its way out with its checkpoint saved, and a late copy (the scheduler's, the launcher's)
    must not kill it before it says so and exits 143. An in-process caller that carries on
    may restore the handler it wants."""
    received: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield received  # signal handlers can only be set from the main thread
        return

    def request(signum, frame) -> None:
        if not received:
            received.append(signum)
        elif signum == signal.SIGINT:
            raise KeyboardInterrupt  # asked twice, by a person: no checkpoint, exit now
        # another SIGTERM: the same stop request (a scheduler's or launcher's copy)

    previous = {s: signal.signal(s, request) for s in STOP_SIGNALS}
    try:
        yield received
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        if received == [signal.SIGTERM]:  # on the way out: late copies must not cut it short
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
