"""``python -m autoint_cli.torchrun [torchrun options] -m autoint_cli train …``: PyTorch's
``torchrun``, quiet when it is stopped.

Plain ``torchrun`` answers a SIGTERM (Slurm's preemption, ``scancel``) or SIGINT by forwarding it
to its workers, which checkpoint at the next step boundary and exit, and then prints its own
``SignalException`` traceback and exits 1; a worker's failure ends in a ``ChildFailedError``
report after the worker's own one-line error. This wrapper runs the same launcher
(`torch.distributed.run`) in-process and turns those two endings into one line and the
shell's exit status: 128 + the signal (143 for SIGTERM: stopped and resumable), or the failed
worker's own status (2 for an `autoint: error:`).

Example::

    python -m autoint_cli.torchrun --standalone --nproc_per_node=2 -m autoint_cli train builtin
"""

from __future__ import annotations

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


def main(argv: list[str] | None = None) -> int:
    from torch.distributed.elastic.multiprocessing.api import SignalException
    from torch.distributed.elastic.multiprocessing.errors import ChildFailedError
    from torch.distributed.run import main as torchrun

    try:
        torchrun(argv)
    except SignalException as e:  # the workers got the signal too and stopped at a step
        print(
            f"autoint: stopped by {e.sigval.name} (run the same command to resume)", file=sys.stderr
        )
        return 128 + int(e.sigval)
    except ChildFailedError as e:  # the failing rank has said why in its own line
        return exit_status(e.failures)
    return 0


if __name__ == "__main__":
    sys.exit(main())
