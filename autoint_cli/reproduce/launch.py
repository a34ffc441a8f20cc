"""Run planned `autoint train` runs: as local subprocesses, or as a SLURM job array (a script we
write; the user's scheduler runs it). Both resume: a run folder with checkpoints is resumed by
`autoint train` itself, and a run whose training exited 0 gets ``reproduce.done`` and is skipped.
"""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from ..fileio import write_text
from ..jobs import Finished, Job, run_jobs
from ..progress import Progress
from .plan import DONE_MARKER, PARTS, PlannedRun

LOG_NAME = "reproduce.log"  # a run's `autoint train` output under the local launcher


def train_command(run: PlannedRun, python: str = sys.executable) -> list[str]:
    return [python, "-m", "autoint_cli", "train", *run.train_args()]


def collect_commands(
    runs: list[PlannedRun], out: Path, eval_args: list[str] = ()
) -> dict[str, list]:
    """Per part (table1, table2, fig6): the `autoint eval` arguments that make its table from
    its runs, beside the published rows, into ``out/eval/<part>``."""
    commands = {}
    for part in PARTS:
        folders = [str(r.folder) for r in runs if part in r.parts]
        if folders:
            dest = str(out / "eval" / part)
            commands[part] = ["eval", *folders, "--compare", "paper", "--out", dest, *eval_args]
    return commands


def run_local(
    runs: list[PlannedRun], parallel: int, say, python: str = sys.executable, console=None
) -> list[PlannedRun]:
    """Train the runs not yet done, ``parallel`` at a time (each resuming its folder, output
    appended to its log); exit status 0 marks a run done. Returns those that failed. Progress
    (runs done of those to train, how many are running and how many failed) on ``console``
    (default: stderr), a bar on a terminal, else plain lines."""
    todo = [r for r in runs if r.state() != "done"]
    for r in runs:
        if r not in todo:
            say(f"skip {r.folder}: already trained")
    by_name, jobs = {}, []
    for r in todo:
        r.folder.mkdir(parents=True, exist_ok=True)
        command = train_command(r, python)
        with open(r.folder / LOG_NAME, "ab") as log:
            log.write(f"$ {shlex.join(command)}\n".encode())
        by_name[str(r.folder)] = r
        jobs.append(Job(str(r.folder), command, r.folder / LOG_NAME))
    failed, done, running = [], [], []
    bar = Progress("reproduce", len(todo), "runs", console)

    def counts() -> str:
        return f"{len(running)} running, {len(failed)} failed"

    def started(job: Job) -> None:
        running.append(job.name)
        bar.advance(0, info=counts())

    def finished(f: Finished) -> None:
        running.remove(f.job.name)
        r = by_name[f.job.name]
        done.append(r)
        if f.returncode == 0:
            write_text(r.folder / DONE_MARKER, shlex.join(f.job.command) + "\n")
            status = "trained"
        else:
            failed.append(r)
            status = f"FAILED (exit {f.returncode}; see {r.folder / LOG_NAME})"
        say(f"[{len(done)}/{len(todo)}] {r.folder}: {status}")
        bar.advance(info=counts())

    with bar:
        run_jobs(jobs, parallel, on_start=started, on_finish=finished)
    return failed


def run_eval(args: list[str], python: str = sys.executable) -> int:
    return subprocess.run([python, "-m", "autoint_cli", *args]).returncode


#: Exit status of a task of the SLURM script: stopped on a signal after a checkpoint, resumable
#: (128 + SIGTERM, what `autoint train` itself returns then). 0: trained; anything else: failed.
STOPPED = 143
GPU_REQUESTS = ("gpus-per-task", "gres")  # how the script asks for a task's GPUs


@dataclass
class SlurmOptions:
    gpus_per_task: int = 1  # K: one training of K processes (torchrun) when K > 1
    cpus_per_task: int = 8
    time: str = "3-00:00:00"  # per task; a task stopped by it requeues itself and resumes
    partition: str | None = None
    max_parallel: int | None = None  # the array's %limit
    extra: tuple[str, ...] = ()  # more #SBATCH lines, e.g. "--account=abc"
    # --gpus-per-task=K needs select/cons_tres; --gres=gpu:K works with cons_res too
    gpu_request: str = "gpus-per-task"
    warn_seconds: int = 120  # SIGUSR1 this long before the time limit: stop and requeue


def run_line(run: PlannedRun) -> str:
    """A runs-file line: the run folder, then the `autoint train` arguments (shell-quoted)."""
    return shlex.join([str(run.folder), *run.train_args()])


def _gpu_line(opts: SlurmOptions) -> list[str]:
    if opts.gpu_request not in GPU_REQUESTS:
        raise ValueError(f"gpu_request {opts.gpu_request!r}: one of {GPU_REQUESTS}")
    if opts.gpus_per_task < 1:
        return []
    if opts.gpu_request == "gres":
        return [f"--gres=gpu:{opts.gpus_per_task}"]
    return [f"--gpus-per-task={opts.gpus_per_task}"]


def slurm_script(runs_file: Path, n_tasks: int, logs: Path, opts: SlurmOptions) -> str:
    """A bash job-array script: task k trains line k+1 of ``runs_file``. Outside SLURM (no
    SLURM_JOB_ID) it runs the training directly, so one task can be run by hand:
    ``SLURM_ARRAY_TASK_ID=3 bash reproduce.sbatch``.

    Preemption: the training runs as the script's child, and the script forwards one SIGTERM
    to it (torchrun passes it to every worker) when SLURM signals the script — SIGUSR1
    ``warn_seconds`` before the time limit (``--signal=B:USR1@…``), SIGTERM on preemption or
    scancel. The training checkpoints at its next step boundary; the task then exits
    `STOPPED`. At the time limit the script requeues its own task (``scontrol requeue``); on
    preemption SLURM requeues it (``--requeue``); after scancel it stays stopped. A requeued
    task resumes its run folder from that checkpoint."""
    limit = f"%{opts.max_parallel}" if opts.max_parallel else ""
    header = [
        "--job-name=autoint-reproduce",
        f"--array=0-{n_tasks - 1}{limit}",
        "--ntasks=1",
        *_gpu_line(opts),
        f"--cpus-per-task={opts.cpus_per_task}",
        f"--time={opts.time}",
        f"--output={logs}/%A_%a.log",  # absolute: sbatch may be called from anywhere
        "--open-mode=append",  # a requeued task appends to its log
        "--requeue",  # preempted (PreemptMode=REQUEUE): the task comes back and resumes
        f"--signal=B:USR1@{opts.warn_seconds}",  # to this script: stop, checkpoint, requeue
        *([f"--partition={opts.partition}"] if opts.partition else []),
        *opts.extra,
    ]
    python = shlex.quote(sys.executable)
    return "\n".join(
        ["#!/bin/bash", *(f"#SBATCH {h}" for h in header)]
        + [
            "# One `autoint train` run per array task; a requeued or re-submitted task resumes",
            "# its run folder. Exit status: 0 trained; "
            f"{STOPPED} stopped on a signal after a checkpoint,",
            "# resumable (requeued at the time limit and on preemption; re-submit after scancel);",
            "# anything else failed (2: bad input; see the log).",
            "set -euo pipefail",
            f"cd {shlex.quote(os.getcwd())}",
            f"RUNS={shlex.quote(str(runs_file.resolve()))}",
            f'PYTHON="${{AUTOINT_PYTHON:-{python}}}"',
            f'NPROC="${{AUTOINT_NPROC:-{max(opts.gpus_per_task, 1)}}}"  # processes per training',
            'task="${SLURM_ARRAY_TASK_ID:?run by sbatch --array, or set it to run one task}"',
            'line="$(sed -n "$((task + 1))p" "$RUNS")"',
            '[ -n "$line" ] || { echo "task $task: no line $((task + 1)) in $RUNS" >&2; exit 2; }',
            'eval "set -- $line"  # the run folder, then the train arguments',
            'run_dir="$1"',
            "shift",
            f'if [ -f "$run_dir/{DONE_MARKER}" ]; then',
            '  echo "task $task: $run_dir already trained"',
            "  exit 0",
            "fi",
            "# several processes (K GPUs): one data-parallel training, K torchrun workers;",
            "# --standalone: its rendezvous on a free port (tasks may share a node)",
            'train=("$PYTHON" -m autoint_cli train)',
            'if [ "$NPROC" -gt 1 ]; then',
            '  train=("$PYTHON" -m autoint_cli.torchrun --standalone',
            '    --nproc_per_node="$NPROC" -m autoint_cli train)',
            "fi",
            'stop="" child=""',
            "stop_training() {  # one SIGTERM to the training: checkpoint at the next step",
            '  [ -n "$stop" ] || { stop="$1"; echo "task $task: $2: stopping at the next step"; }',
            '  [ -z "$child" ] || kill -TERM "$child" 2>/dev/null || true',
            "}",
            """trap 'stop_training time "time limit near (SIGUSR1)"' USR1""",
            "trap 'stop_training term SIGTERM' TERM",
            'echo "task $task: training $run_dir"',
            '"${train[@]}" "$@" &  # a child, so that the traps run while it trains',
            "child=$!",
            '[ -z "$stop" ] || kill -TERM "$child"  # a signal came before the child started',
            "while :; do",
            '  rc=0; wait "$child" || rc=$?',
            '  kill -0 "$child" 2>/dev/null || break  # else a trap ended the wait: wait again',
            "done",
            'if [ "$rc" -eq 0 ]; then',
            f'  printf "%s\\n" "$line" > "$run_dir/.{DONE_MARKER}.tmp"',
            f'  mv "$run_dir/.{DONE_MARKER}.tmp" "$run_dir/{DONE_MARKER}"',
            '  echo "task $task: trained $run_dir"',
            "  exit 0",
            "fi",
            f'if [ -z "$stop" ] && [ "$rc" -ne {STOPPED} ]; then',
            '  echo "task $task: training $run_dir failed (exit $rc)" >&2',
            '  exit "$rc"',
            "fi",
            'echo "task $task: stopped $run_dir at a checkpoint (exit $rc): resumable"',
            'if [ "$stop" = time ] && [ -n "${SLURM_JOB_ID:-}" ]; then',
            '  scontrol requeue "$SLURM_JOB_ID" || echo "task $task: not requeued: re-submit" >&2',
            "fi",
            f"exit {STOPPED}",
            "",
        ]
    )


def write_slurm(runs: list[PlannedRun], folder: Path, opts: SlurmOptions) -> tuple[Path, Path]:
    """Write ``folder/runs.txt`` (one run a line) and ``folder/reproduce.sbatch``."""
    runs_file = folder / "runs.txt"
    write_text(runs_file, "".join(run_line(r) + "\n" for r in runs))
    script = folder / "reproduce.sbatch"
    write_text(script, slurm_script(runs_file, len(runs), (folder / "logs").resolve(), opts))
    (folder / "logs").mkdir(parents=True, exist_ok=True)
    return runs_file, script
