"""``python -m autoint_cli.torchrun [torchrun options] -m autoint_cli train …``: PyTorch's
``torchrun``, quiet when it is stopped.

Plain ``torchrun`` answers a SIGTERM (Slurm's preemption, ``scancel``) or SIGINT by forwarding it
to its workers, which checkpoint at the next step boundary and exit, and then prints its own
``SignalException`` traceback and exits 1; a worker's failure ends in a ``ChildFailedError``
report after the worker's own one-line error. This wrapper runs the same launcher
(`torch.distributed.run`) in-process and turns those two endings into one line and the
shell's exit status: 128 + the signal (143 for SIGTERM: stopped and resumable), or the failed
worker's own status (2 for an `autoint: error:`). Repeated SIGTERMs (SLURM signals every
process of a job step and the batch script forwards its own copy) are one stop request: only
the first raises in the launcher, so later copies cannot cut its shutdown short (while it
forwards the signal and waits for the workers' checkpoints) or print tracebacks.

Example::

    python -m autoint_cli.torchrun --standalone --nproc_per_node=2 -m autoint_cli train builtin
"""

from __future__ import annotations

import signal
import sys


def exit_status(failures: dict) -> int:
    """The status to exit with for torchrun's per-rank failures (``ProcessFailure.exitcode``; a
    negative code is death by that signal): the first rank's, as the shell would say it.

    >>> class F:  # a ProcessFailure's exit code
    ...     def __init__(self, exitcode): self.exitcode = exitcode
    >>> exit_status({1: F(1), 0: F(2)}), exit_status({0: F(-9)}), exit_status({})
    (2, 137, 1)
    """
    for _, failure in sorted(failures.items()):
        code = int(failure.exitcode)
        return 128 - code if code < 0 else code or 1
    return 1


def once_per_stop(handler):
    """Wrap torchrun's termination handler (``handler(signum, frame)``, which raises) so that a
    SIGTERM after the first stop signal does nothing; any other signal still reaches it (a
    second Ctrl-C stops at once, as in `autoint train`).

    >>> calls = []
    >>> handle = once_per_stop(lambda signum, frame: calls.append(signum))
    >>> for s in (signal.SIGTERM, signal.SIGTERM, signal.SIGINT, signal.SIGTERM):
    ...     handle(s, None)
    >>> [signal.Signals(s).name for s in calls]
    ['SIGTERM', 'SIGINT']
    """
    stopping: list[int] = []

    def handle(signum, frame) -> None:
        if stopping and signum == signal.SIGTERM:
            return  # a scheduler's or the batch script's copy of the same stop request
        stopping.append(signum)
        handler(signum, frame)

    return handle


def main(argv: list[str] | None = None) -> int:
    from torch.distributed.elastic.multiprocessing import api
    from torch.distributed.elastic.multiprocessing.errors import ChildFailedError
    from torch.distributed.run import main as torchrun

    # torchrun installs api._terminate_process_handler when it starts its workers
    if callable(getattr(api, "_terminate_process_handler", None)):
        api._terminate_process_handler = once_per_stop(api._terminate_process_handler)
    try:
        torchrun(argv)
    except api.SignalException as e:  # the workers got the signal too and stopped at a step
        if e.sigval == signal.SIGTERM:  # on the way out: late copies must not kill it
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
        print(
            f"autoint: stopped by {e.sigval.name} (run the same command to resume)", file=sys.stderr
        )
        return 128 + int(e.sigval)
    except ChildFailedError as e:  # the failing rank has said why in its own line
        return exit_status(e.failures)
    return 0


if __name__ == "__main__":
    sys.exit(main())
