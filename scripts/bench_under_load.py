#!/usr/bin/env python
"""The demo's training alone and beside busy single-thread processes, under thread policies.

Each measurement is a fresh ``autoint train builtin`` subprocess (the demo's preset, validation
off, at most ``--steps`` steps or ``--seconds`` of training, whichever comes first); its rays/s
come from its ``log.csv`` between the first logged step (warm-up excluded) and the last.
"Under load" means ``--busy`` single-thread processes doing torch matmuls run beside it; they
are started once, and paused (SIGSTOP) while a run is measured alone, so alone and loaded runs
interleave cheaply. A policy is an environment for the training process plus ``train.threads``:

- ``old``: ``GOMP_SPINCOUNT=300000``, libgomp's default spin when no wait policy is set (idle
  OpenMP workers spin a few milliseconds), and all cores: autoint before its thread policy;
- ``1thread``: the same spin, ``train.threads=1``;
- ``active``: ``OMP_WAIT_POLICY=ACTIVE`` (workers spin for minutes), all cores;
- ``passive``: ``OMP_WAIT_POLICY=PASSIVE`` (idle workers sleep at once), all cores;
- ``both``: ``OMP_WAIT_POLICY=PASSIVE``, ``train.threads=1``;
- ``new``: nothing forced, i.e. autoint's own start-up policy (`autoint_cli.threads`).

Fair share under load: the rays/s the ``old`` policy reaches alone × cores / (busy + cores),
i.e. what the demo's threads would get if every runnable thread got the same CPU time. Rounds
interleave every (policy, alone|loaded) pair; each figure is the median over rounds with its
min–max. This deliberately overloads the computer: on a shared one, run it while nobody else's
jobs run.

    python scripts/bench_under_load.py --rounds 3 --seconds 6
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
from autoint_cli.training.logs import read_log  # noqa: E402

RAYS_PER_STEP = 1024  # the builtin preset's

#: policy name → (environment forced on the training process, train.threads; 0: not set)
POLICIES = {
    "old": ({"GOMP_SPINCOUNT": "300000"}, 0),
    "1thread": ({"GOMP_SPINCOUNT": "300000"}, 1),
    "active": ({"OMP_WAIT_POLICY": "ACTIVE"}, 0),
    "passive": ({"OMP_WAIT_POLICY": "PASSIVE"}, 0),
    "both": ({"OMP_WAIT_POLICY": "PASSIVE"}, 1),
    "new": ({}, 0),
}

#: One busy process: single-thread float32 matmuls forever; says "ready" once it computes.
BUSY = (
    "import torch, sys\n"
    "torch.set_num_threads(1)\n"
    "a = torch.randn(256, 256)\n"
    "a @ a\n"
    "print('ready', flush=True)\n"
    "while True:\n"
    "    a @ a\n"
)

#: The run's environment: the user's, less every variable a policy may force.
POLICY_VARS = ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def train_once(folder: Path, env: dict[str, str], threads: int, steps: int, seconds: float):
    """(rays/s, load average at the start) of one run."""
    overrides = [
        f"train.steps={steps}",
        f"train.max_minutes={seconds / 60}",
        f"train.rays_per_step={RAYS_PER_STEP}",
        "train.val_every=0",
        "train.log_every=1",
        f"train.ckpt_every={steps}",
    ] + ([f"train.threads={threads}"] if threads else [])
    argv = [
        sys.executable,
        "-c",
        "import sys; from autoint_cli.cli.main import main; sys.exit(main())",
        "train",
        "builtin",
        "--run-dir",
        str(folder),
        "--restart",
    ]
    for o in overrides:
        argv += ["--set", o]
    base = {k: v for k, v in os.environ.items() if k not in POLICY_VARS}
    load = os.getloadavg()[0]
    proc = subprocess.run(argv, env={**base, **env}, capture_output=True, text=True, cwd=REPO)
    if proc.returncode:
        raise SystemExit(f"training failed (exit {proc.returncode}):\n{proc.stderr[-2000:]}")
    rows = read_log(folder / "log.csv")
    if not rows:
        raise SystemExit(f"{folder}: no logged step; raise --seconds")
    # from the first logged step on (warm-up excluded); a run that logged one step only (very
    # slow under load) is timed from its start, warm-up included: a lower figure, never higher
    first = rows[0] if len(rows) > 1 else {"step": 0, "wall_seconds": 0.0}
    last = rows[-1]
    rate = (
        (last["step"] - first["step"])
        * RAYS_PER_STEP
        / (last["wall_seconds"] - first["wall_seconds"])
    )
    return rate, load


def start_busy(n: int) -> list[subprocess.Popen]:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    procs = [
        subprocess.Popen([sys.executable, "-c", BUSY], env=env, stdout=subprocess.PIPE, text=True)
        for _ in range(n)
    ]
    for p in procs:
        if p.stdout.readline().strip() != "ready":
            raise SystemExit("a busy process failed to start")
    return procs


def signal_all(procs, signum) -> None:
    for p in procs:
        p.send_signal(signum)


def summary(values: list[float]) -> str:
    lo, mid, hi = (f(values) / 1e3 for f in (min, statistics.median, max))
    return f"{mid:6.2f}k ({lo:.2f}–{hi:.2f}k)"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=3, help="interleaved repeats (default 3)")
    ap.add_argument("--steps", type=int, default=400, help="most steps per run (default 400)")
    ap.add_argument("--seconds", type=float, default=6.0, help="most training seconds per run")
    ap.add_argument("--busy", type=int, default=4, help="busy single-thread processes (4)")
    ap.add_argument("--alone", default="old,new", help="policies measured alone")
    ap.add_argument("--loaded", default="old,1thread,new", help="policies under load")
    args = ap.parse_args()
    plan = [(p, False) for p in args.alone.split(",")] + [(p, True) for p in args.loaded.split(",")]
    for policy, _ in plan:
        if policy not in POLICIES:
            raise SystemExit(f"bench_under_load: unknown policy {policy!r} ({', '.join(POLICIES)})")
    if "old" not in args.alone.split(","):
        raise SystemExit("bench_under_load: --alone must include old (the fair share's base)")
    n_cores = len(os.sched_getaffinity(0))
    print(f"cores {n_cores}, busy processes {args.busy}, load at start {os.getloadavg()[0]:.2f}")
    rates: dict[tuple[str, bool], list[float]] = {key: [] for key in plan}
    busy = start_busy(args.busy)
    started = time.perf_counter()
    try:
        signal_all(busy, signal.SIGSTOP)
        with tempfile.TemporaryDirectory() as tmp:
            for r in range(args.rounds):
                for policy, loaded in plan:
                    env, threads = POLICIES[policy]
                    signal_all(busy, signal.SIGCONT if loaded else signal.SIGSTOP)
                    rate, load = train_once(
                        Path(tmp) / "run", env, threads, args.steps, args.seconds
                    )
                    rates[policy, loaded].append(rate)
                    where = "loaded" if loaded else "alone "
                    print(
                        f"round {r + 1} {where} {policy:8s} {rate / 1e3:6.2f}k rays/s "
                        f"(load average {load:.1f})",
                        flush=True,
                    )
    finally:
        signal_all(busy, signal.SIGCONT)
        for p in busy:
            p.kill()
            p.wait()
    alone = statistics.median(rates["old", False])
    fair = alone * n_cores / (args.busy + n_cores)
    print(
        f"\n{len(plan) * args.rounds} runs in {time.perf_counter() - started:.0f} s; fair share "
        f"under load = {alone / 1e3:.2f}k × {n_cores} / ({args.busy} + {n_cores}) "
        f"= {fair / 1e3:.2f}k rays/s"
    )
    print(f"{'policy':10s} {'':7s} {'rays/s: median (min–max)':26s} share of fair (min–max)")
    for policy, loaded in plan:
        vals = rates[policy, loaded]
        base = fair if loaded else alone
        what = "of fair" if loaded else "of old "
        shares = [v / base for v in vals]
        print(
            f"{policy:10s} {'loaded' if loaded else 'alone':7s} {summary(vals):26s} "
            f"{statistics.median(shares):.2f} {what} ({min(shares):.2f}–{max(shares):.2f})"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
