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
from .plan import DONE_MARKER, PARTS, Run

LOG_NAME = "reproduce.log"  # a run's `autoint train` output under the local launcher


def train_command(run: Run, python: str = sys.executable) -> list[str]:
    return [python, "-m", "autoint_cli", "train", *run.train_args()]


def collect_commands(runs: list[Run], out: Path, eval_args: list[str] = ()) -> dict[str, list]:
    """Per part (table1, table2, fig6): the `autoint eval` arguments that make its table from
    its runs, beside the published rows, into ``out/eval/<part>``."""
    commands = {}
    for part in PARTS:
        folders = [str(r.folder) for r in runs if part in r.parts]
        if folders:
            dest = str(out / "eval" / part)
            commands[part] = ["eval", *folders, "--compare", "paper", "--out", dest, *eval_args]
    return commands


def run_local(runs: list[Run], parallel: int, say, python: str = sys.executable) -> list[Run]:
    """Train the runs not yet done, ``parallel`` at a time (each resuming its folder, output
    appended to its log); exit status 0 marks a run done. Returns those that failed."""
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
    failed, done = [], []

    def finished(f: Finished) -> None:
        r = by_name[f.job.name]
        done.append(r)
        if f.returncode == 0:
            write_text(r.folder / DONE_MARKER, shlex.join(f.job.command) + "\n")
            status = "trained"
        else:
            failed.append(r)
            status = f"FAILED (exit {f.returncode}; see {r.folder / LOG_NAME})"
        say(f"[{len(done)}/{len(todo)}] {r.folder}: {status}")

    run_jobs(jobs, parallel, on_finish=finished)
    return failed


def run_eval(args: list[str], python: str = sys.executable) -> int:
    return subprocess.run([python, "-m", "autoint_cli", *args]).returncode


@dataclass
class SlurmOptions:
    gpus_per_task: int = 1
    cpus_per_task: int = 8
    time: str = "3-00:00:00"  # per task; a task stopped by it resumes when re-submitted
    partition: str | None = None
    max_parallel: int | None = None  # the array's %limit
    extra: tuple[str, ...] = ()  # more #SBATCH lines, e.g. "--account=abc"


def run_line(run: Run) -> str:
    """A runs-file line: the run folder, then the `autoint train` arguments (shell-quoted)."""
    return shlex.join([str(run.folder), *run.train_args()])


def slurm_script(runs_file: Path, n_tasks: int, logs: Path, opts: SlurmOptions) -> str:
    """A bash job-array script: task k trains line k+1 of ``runs_file``. Outside SLURM (no
    SLURM_JOB_ID) it runs the training directly, so one task can be run by hand:
    ``SLURM_ARRAY_TASK_ID=3 bash reproduce.sbatch``."""
    limit = f"%{opts.max_parallel}" if opts.max_parallel else ""
    header = [
        "--job-name=autoint-reproduce",
        f"--array=0-{n_tasks - 1}{limit}",
        "--ntasks=1",
        f"--gpus-per-task={opts.gpus_per_task}",
        f"--cpus-per-task={opts.cpus_per_task}",
        f"--time={opts.time}",
        f"--output={logs}/%A_%a.log",  # absolute: sbatch may be called from anywhere
        "--open-mode=append",
        "--signal=TERM@120",  # SIGTERM 2 min before the limit: `autoint train` checkpoints
        *([f"--partition={opts.partition}"] if opts.partition else []),
        *opts.extra,
    ]
    python = shlex.quote(sys.executable)
    return "\n".join(
        ["#!/bin/bash", *(f"#SBATCH {h}" for h in header)]
        + [
            "# One `autoint train` run per array task; a re-submitted task resumes its folder.",
            "set -euo pipefail",
            f"cd {shlex.quote(os.getcwd())}",
            f"RUNS={shlex.quote(str(runs_file.resolve()))}",
            f'PYTHON="${{AUTOINT_PYTHON:-{python}}}"',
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
            "launch=()",
            'if [ -n "${SLURM_JOB_ID:-}" ] && command -v srun >/dev/null; then',
            "  launch=(srun --ntasks=1)",
            "fi",
            "# several GPUs per task (--gpus-per-task K): one training over all K, K torchrun",
            "# processes (data-parallel, `python -m autoint_cli train` on each)",
            'train=("$PYTHON" -m autoint_cli train)',
            'if [ "${SLURM_GPUS_PER_TASK:-1}" -gt 1 ]; then',
            '  train=("$PYTHON" -m torch.distributed.run --standalone',
            '    --nproc_per_node="$SLURM_GPUS_PER_TASK" -m autoint_cli train)',
            "fi",
            'echo "task $task: training $run_dir"',
            '${launch[@]+"${launch[@]}"} "${train[@]}" "$@"',
            f'printf "%s\\n" "$line" > "$run_dir/.{DONE_MARKER}.tmp"',
            f'mv "$run_dir/.{DONE_MARKER}.tmp" "$run_dir/{DONE_MARKER}"',
            "",
        ]
    )


def write_slurm(runs: list[Run], folder: Path, opts: SlurmOptions) -> tuple[Path, Path]:
    """Write ``folder/runs.txt`` (one run a line) and ``folder/reproduce.sbatch``."""
    runs_file = folder / "runs.txt"
    write_text(runs_file, "".join(run_line(r) + "\n" for r in runs))
    script = folder / "reproduce.sbatch"
    write_text(script, slurm_script(runs_file, len(runs), (folder / "logs").resolve(), opts))
    (folder / "logs").mkdir(parents=True, exist_ok=True)
    return runs_file, script
