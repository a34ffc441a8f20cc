"""Commands run as local subprocesses, a few at a time: the one launcher behind `autoint
reproduce`'s local mode, `autoint compare` and the ``autoint reproduce`` studies.

Each job's output is appended to its log file; each finished job reports its exit status and
the CPU time it used (user + system, from ``wait4``), which is what CPU-time budgets on a
shared machine are checked against.

Example::

    jobs = [Job("N8", ["autoint", "train", "cfg.yaml"], Path("runs/N8.log"), threads=1)]
    for done in run_jobs(jobs, parallel=2):
        print(done.job.name, done.returncode, f"{done.cpu_seconds / 60:.1f} CPU-min")
"""

from __future__ import annotations

import math
import os
import subprocess
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from .errors import UserError


@dataclass(frozen=True)
class Job:
    name: str  # how reports name it
    command: list[str]  # argv
    log: Path  # stdout and stderr are appended here
    threads: int = 0  # OMP_NUM_THREADS of the process (0: inherited)


@dataclass(frozen=True)
class Finished:
    job: Job
    returncode: int
    cpu_seconds: float  # user + system time of the process (nan where wait4 is missing)


def run_jobs(
    jobs: Sequence[Job],
    parallel: int,
    on_start: Callable[[Job], None] | None = None,
    on_finish: Callable[[Finished], None] | None = None,
    poll_seconds: float = 0.2,
) -> list[Finished]:
    """Run ``jobs`` in order, at most ``parallel`` at once; returns them as they finished."""
    queue, running, finished = list(jobs), [], []
    while queue or running:
        while queue and len(running) < max(1, parallel):
            job = queue.pop(0)
            running.append((job, *_start(job)))
            if on_start:
                on_start(job)
        time.sleep(poll_seconds)
        for item in list(running):
            job, proc, log = item
            done = _reap(proc)
            if done is None:
                continue
            running.remove(item)
            log.close()
            result = Finished(job, *done)
            finished.append(result)
            if on_finish:
                on_finish(result)
    return finished


def run_all(
    jobs: Sequence[Job],
    parallel: int,
    on_start: Callable[[Job], None] | None = None,
    on_finish: Callable[[Finished], None] | None = None,
) -> list[Finished]:
    """`run_jobs`, then a `UserError` naming every job that failed (their logs are named by the
    job, beside the first job's log)."""
    done = run_jobs(jobs, parallel, on_start, on_finish)
    failed = [f.job.name for f in done if f.returncode]
    if failed:
        raise UserError(f"{jobs[0].log.parent}: failed: {', '.join(failed)} (see NAME.log there)")
    return done


def thread_env(threads: int) -> dict[str, str]:
    """This process's environment with OMP_NUM_THREADS set to ``threads`` (0: unchanged)."""
    return {**os.environ, **({"OMP_NUM_THREADS": str(threads)} if threads else {})}


def _start(job: Job) -> tuple[subprocess.Popen, object]:
    job.log.parent.mkdir(parents=True, exist_ok=True)
    log = open(job.log, "ab")  # noqa: SIM115 — closed when the process has ended
    env = thread_env(job.threads)
    proc = subprocess.Popen(job.command, stdout=log, stderr=subprocess.STDOUT, env=env)
    return proc, log


def _reap(proc: subprocess.Popen) -> tuple[int, float] | None:
    """(exit status, CPU seconds) once ``proc`` has ended, else None."""
    if not hasattr(os, "wait4"):  # not POSIX: no per-child CPU time
        code = proc.poll()
        return None if code is None else (code, math.nan)
    pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
    if not pid:
        return None
    proc.returncode = os.waitstatus_to_exitcode(status)  # reaped here, so Popen must not wait
    return proc.returncode, usage.ru_utime + usage.ru_stime
