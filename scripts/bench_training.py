#!/usr/bin/env python
"""One training step of a run config under variants (precision, fused kernels, …), interleaved.

Each variant is a list of ``--set`` overrides applied to CONFIG. One long-lived worker process
per variant builds the `Trainer` (scene loaded, model and optimiser made, a few warm-up steps:
kernels compiled, allocator primed) and times steps on request; rounds interleave the variants
(A B C A B C …), so passing load hits all alike. Each variant's ms/step and its ratio to the
first variant are formed within a round and reported as the median over rounds with the min–max.
With ``--threads 1`` the clock is each worker's thread CPU time, so the figures hold on a
loaded machine.

    python scripts/bench_training.py configs/blender/lego_cpu.yaml \\
        --variant fp32 train.precision=fp32 --variant bf16 train.precision=bf16 \\
        --variant fp32-fused train.fused_kernels=true --rounds 5 --steps 5 --threads 1
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
from bench_workers import PipeWorker, reply  # noqa: E402

from autoint_cli.config import load_config  # noqa: E402
from autoint_cli.errors import UserError  # noqa: E402
from autoint_cli.jobs import thread_env  # noqa: E402
from autoint_cli.presets import resolve_config  # noqa: E402
from autoint_cli.training.config import RunConfig  # noqa: E402


def serve(config: str, overrides: list[str], threads: int) -> None:
    """Worker: build the trainer, then answer 'time N' / 'quit' lines on stdin."""
    import torch

    from autoint_cli.device import keep_freed_memory, pick_device
    from autoint_cli.training.run import scene_source
    from autoint_cli.training.trainer import Trainer

    torch.set_num_threads(threads or torch.get_num_threads())
    cfg = load_config(RunConfig, resolve_config(config), overrides)
    device = pick_device(cfg.device)
    if device.type == "cpu":
        keep_freed_memory()  # as `autoint train` does
    clock = time.thread_time if threads == 1 else time.perf_counter
    with tempfile.TemporaryDirectory() as folder:
        trainer = Trainer(cfg, Path(folder), scene_source(cfg), device)
        for _ in range(3):  # warm-up: compiled kernels, allocator
            trainer.train_step()
        reply({"ready": True, "threads": torch.get_num_threads()})
        for line in sys.stdin:
            cmd = line.split()
            if cmd[0] != "time":
                return
            times = []
            for _ in range(int(cmd[1])):
                t0 = clock()
                trainer.train_step()
                times.append(clock() - t0)
            reply({"ms": 1e3 * statistics.median(times)})


def start_worker(config: str, overrides: list[str], threads: int) -> PipeWorker:
    cmd = [sys.executable, __file__, config, "--worker", *overrides, "--threads", str(threads)]
    return PipeWorker(cmd, thread_env(threads))


def spread(values: list[float], fmt: str) -> str:
    return f"{statistics.median(values):{fmt}} ({min(values):{fmt}}–{max(values):{fmt}})"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("config", help="YAML config or preset name")
    p.add_argument(
        "--variant",
        nargs="+",
        action="append",
        metavar=("NAME", "KEY=VALUE"),
        default=[],
        help="a name, then its --set overrides (repeatable)",
    )
    p.add_argument(
        "--set",
        dest="common",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="an override for every variant (repeatable)",
    )
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--steps", type=int, default=5, help="timed steps per variant per round")
    p.add_argument("--threads", type=int, default=1, help="torch threads per worker (0: all)")
    p.add_argument("--worker", nargs="*", help=argparse.SUPPRESS)
    args = p.parse_args()  # fmt: skip
    if not args.variant and args.worker is None:
        p.error("give at least one --variant NAME [KEY=VALUE ...]")
    try:
        if args.worker is not None:
            return serve(args.config, args.worker, args.threads)
        return compare(args)
    except UserError as e:  # a bad config, override or scene: one line, as `autoint` prints it
        print(f"bench_training.py: error: {e}", file=sys.stderr)
        sys.exit(2)


def compare(args) -> None:
    """Interleave the variants' workers and print the table."""
    for v in args.variant:  # bad configs fail here, in one line, before any worker starts
        load_config(RunConfig, resolve_config(args.config), [*args.common, *v[1:]])
    print("load average {:.2f} {:.2f} {:.2f} at start".format(*os.getloadavg()), flush=True)
    names = [v[0] for v in args.variant]
    workers = [
        start_worker(args.config, [*args.common, *v[1:]], args.threads) for v in args.variant
    ]
    try:
        rows = []
        for r in range(args.rounds):
            order = list(range(len(workers)))
            order = order[r % len(order) :] + order[: r % len(order)]  # rotate who goes first
            ms = {i: workers[i].ask(f"time {args.steps}")["ms"] for i in order}
            rows.append([ms[i] for i in range(len(workers))])
    finally:
        for w in workers:
            w.close()
    print(f"\n{args.config} {' '.join(args.common)}: {args.rounds} interleaved rounds × "
          f"{args.steps} steps, {args.threads or 'all'} thread(s) per worker")  # fmt: skip
    print("| variant | overrides | ms/step median (min–max) | speed-up vs first |")
    print("|---|---|---:|---:|")
    for i, v in enumerate(args.variant):
        ratio = [row[0] / row[i] for row in rows]
        print(f"| {names[i]} | {' '.join(v[1:]) or '–'} | {spread([r[i] for r in rows], '.1f')} "
              f"| {spread(ratio, '.2f')}× |")  # fmt: skip
    print("load average {:.2f} {:.2f} {:.2f} at end".format(*os.getloadavg()))


if __name__ == "__main__":
    main()
