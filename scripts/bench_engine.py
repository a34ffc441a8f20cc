#!/usr/bin/env python
"""Benchmark one training step of the grad network ∂Φ/∂x against the alternatives.

Variants:
  explicit       this engine: forward-mode jets + memory-lean autograd Functions
  explicit-bf16  the same under torch.autocast(bfloat16)
  autograd       (a) the direct implementation: Φ forward, torch.autograd.grad(create_graph=True),
                 then backward (double backward)
  jvp            (b) torch.func.jvp of Φ along e_t, then backward
  integral       (c) one training step of the integral network Φ itself (the FLOP floor of a grad
                 step is 2× this)

Each step is forward + backward + Adam step on an MSE loss.

Timing, honest on a shared machine: one long-lived worker process per variant (warmed up: kernels
compiled, allocator primed — glibc told to reuse freed blocks, as `autoint train` does on CPU),
driven over a pipe. Rounds interleave the variants (A B C A B C …); in each round every variant
times ``--steps`` steps and keeps their median, so passing load hits all variants alike. Each
ratio is formed within a round and reported as the median over rounds with its min–max.

Peak memory: a fresh process per variant with the default allocator (which returns freed blocks,
so RSS follows the live tensors): RSS high-water mark of two full-size steps above the RSS before
them (kernels compiled on a tiny batch first).

    python scripts/bench_engine.py                 # paper size (117 → 10×256 Swish → 1)
    python scripts/bench_engine.py --sizes tiny --batches 8192 --rounds 3
    python scripts/bench_engine.py --device cuda   # on a GPU (memory: torch.cuda peak)
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

from bench_workers import PipeWorker, reply

SIZES = {"paper": (117, 256, 10), "tiny": (117, 128, 6)}  # inputs, width, Linear layers
VARIANTS = ["explicit", "explicit-bf16", "autograd", "jvp", "integral"]
# name, numerator variant, denominator variant, target text: ratio = ms(num) / ms(den)
RATIOS = [
    ("speed-up over autograd double backward (a)", "autograd", "explicit", "≥ 1.3×", 1.3, "ge"),
    ("speed-up over torch.func.jvp (b)", "jvp", "explicit", "≥ 1.4×", 1.4, "ge"),
    ("explicit / integral step (c)", "explicit", "integral", "≤ 2.1× (FLOP floor 2×)", 2.1, "le"),
    ("bf16 autocast speed-up", "explicit", "explicit-bf16", "≥ 3×", 3.0, "ge"),
]


def rss_kib(field: str) -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field):
                return int(line.split()[1])
    raise RuntimeError(field)


class Bench:
    """One variant at one size and batch, set up once and stepped on request."""

    def __init__(
        self, variant: str, size: str, batch: int, device: str, threads: int | None, compiled=False
    ):
        import torch

        from autoint_cli.engine import IntegralNetwork, mlp
        from autoint_cli.engine.ops import set_compiled_kernels

        if threads:
            torch.set_num_threads(threads)
        self.torch, self.variant, self.device = torch, variant, torch.device(device)
        torch.manual_seed(0)
        d_in, width, layers = SIZES[size]
        self.net = IntegralNetwork(mlp(d_in, 1, width, layers, "swish"), d_in).to(self.device)
        set_compiled_kernels(self.net, compiled)
        self.opt = torch.optim.Adam(self.net.parameters(), lr=1e-4)
        self.full = (
            torch.rand(batch, d_in, device=self.device),
            torch.rand(batch, 1, device=self.device),
        )
        self.x, self.target = (t[:64] for t in self.full)
        self.step()  # warm-up on a tiny batch: compiles the fused kernels (dynamic shapes)
        self.x, self.target = self.full

    def grad_out(self):
        torch, net, x = self.torch, self.net, self.x
        if self.variant == "explicit":
            return net.grad(x, (0,))
        if self.variant == "explicit-bf16":
            with torch.autocast(self.device.type, dtype=torch.bfloat16):
                return net.grad(x, (0,)).float()
        if self.variant == "autograd":
            xr = x.clone().requires_grad_(True)
            (g,) = torch.autograd.grad(net(xr).sum(), xr, create_graph=True)
            return g[:, :1]
        if self.variant == "jvp":
            tangent = torch.zeros_like(x)
            tangent[:, 0] = 1
            return torch.func.jvp(net, (x,), (tangent,))[1]
        if self.variant == "integral":
            return net(x)
        raise ValueError(self.variant)

    def step(self) -> None:
        loss = (self.grad_out() - self.target).pow(2).mean()
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()

    def timed(self, steps: int) -> float:
        """Median ms of ``steps`` steps."""
        from autoint_cli.device import synchronize

        times = []
        for _ in range(steps):
            synchronize(self.device)
            t0 = time.perf_counter()
            self.step()
            synchronize(self.device)
            times.append(time.perf_counter() - t0)
        return 1e3 * statistics.median(times)

    def bf16_error(self) -> float:
        torch = self.torch
        with torch.no_grad():
            x = self.x[:4096]
            ref = self.net.grad(x, (0,))
            with torch.autocast(self.device.type, dtype=torch.bfloat16):
                low = self.net.grad(x, (0,)).float()
        return ((low - ref).norm() / ref.norm()).item()


def serve(args) -> None:
    """Worker: build the variant, then answer 'time N' / 'bf16' / 'quit' lines on stdin."""
    from autoint_cli.device import keep_freed_memory

    keep_freed_memory()
    v, size, batch = args.worker
    bench = Bench(v, size, int(batch), args.device, args.threads, not args.eager)
    bench.timed(1)  # the first full-size step is a warm-up too
    reply({"ready": True, "threads": bench.torch.get_num_threads()})
    for line in sys.stdin:
        cmd = line.split()
        if cmd[0] == "time":
            reply({"ms": bench.timed(int(cmd[1]))})
        elif cmd[0] == "bf16":
            reply({"bf16_rel_error": bench.bf16_error()})
        else:
            return


def peak_memory(args) -> None:
    """Fresh process, default allocator: peak memory of two full-size steps (MiB)."""
    v, size, batch = args.memory
    bench = Bench(v, size, int(batch), args.device, args.threads, not args.eager)
    torch = bench.torch
    if bench.device.type == "cuda":
        torch.cuda.synchronize()
        base = torch.cuda.memory_allocated()
        torch.cuda.reset_peak_memory_stats()
        bench.step(), bench.step()
        peak = (torch.cuda.max_memory_allocated() - base) / 2**20
    else:
        base = rss_kib("VmRSS")
        bench.step(), bench.step()
        peak = (rss_kib("VmHWM") - base) / 1024
    print(json.dumps({"peak_mib": peak}))


def start_worker(args, variant: str, size: str, batch: int) -> PipeWorker:
    cmd = [sys.executable, __file__, "--worker", variant, size, str(batch)]
    return PipeWorker(cmd + common_flags(args))


def common_flags(args) -> list[str]:
    flags = ["--device", args.device]
    flags += ["--threads", str(args.threads)] if args.threads else []
    return flags + (["--eager"] if args.eager else [])


def run_config(args, size: str, batch: int) -> dict:
    workers = {}
    try:
        for v in args.variants:  # one warm process per variant, alive for all rounds
            workers[v] = start_worker(args, v, size, batch)
        rounds = []
        for _ in range(args.rounds):
            rounds.append({v: w.ask(f"time {args.steps}")["ms"] for v, w in workers.items()})
        extra = workers["explicit-bf16"].ask("bf16") if "explicit-bf16" in workers else {}
        threads = next(iter(workers.values())).info["threads"]
    finally:
        for w in workers.values():
            w.close()
    memory = {}
    for v in args.variants:  # a fresh process each, default allocator
        cmd = [sys.executable, __file__, "--memory", v, size, str(batch)] + common_flags(args)
        out = subprocess.run(cmd, capture_output=True, text=True, check=True)
        memory[v] = json.loads(out.stdout.strip().splitlines()[-1])["peak_mib"]
    return {"size": size, "batch": batch, "threads": threads, "rounds": rounds,
            "peak_mib": memory, **extra}  # fmt: skip


def spread(values: list[float]) -> tuple[float, float, float]:
    return statistics.median(values), min(values), max(values)


def report(res: dict) -> list[dict]:
    d_in, width, layers = SIZES[res["size"]]
    rounds, mem = res["rounds"], res["peak_mib"]
    head = f"{res['size']}: {d_in} inputs, {layers} Linear × {width}, Swish; batch {res['batch']}"
    print(f"\n## {head}; {len(rounds)} interleaved rounds, {res['threads']} threads")
    print("| variant | ms/step median (min–max over rounds) | peak MiB |")
    print("|---|---:|---:|")
    for v in rounds[0]:
        med, lo, hi = spread([r[v] for r in rounds])
        print(f"| {v} | {med:.1f} ({lo:.1f}–{hi:.1f}) | {mem[v]:.0f} |")
    checks = []
    for name, num, den, text, bound, sense in RATIOS:
        if num in rounds[0] and den in rounds[0]:
            med, lo, hi = spread([r[num] / r[den] for r in rounds])
            ok = med >= bound if sense == "ge" else med <= bound
            checks.append({"name": name, "median": med, "min": lo, "max": hi, "target": text,
                           "pass": ok})  # fmt: skip
    if "explicit" in mem and "autograd" in mem:
        m = mem["explicit"] / mem["autograd"]
        checks.append({"name": "peak memory vs (a)", "median": m, "min": m, "max": m,
                       "target": "≤ 0.6×", "pass": m <= 0.6})  # fmt: skip
    for c in checks:
        print(f"- {c['name']}: {c['median']:.2f}× ({c['min']:.2f}–{c['max']:.2f}), "
              f"target {c['target']}: {'PASS' if c['pass'] else 'FAIL'}")  # fmt: skip
    if "bf16_rel_error" in res:
        print(f"- bf16 derivative relative error vs fp32: {res['bf16_rel_error']:.2e}")
    return checks


def load_text() -> str:
    return "load average {:.2f} {:.2f} {:.2f}".format(*os.getloadavg())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--sizes", nargs="+", default=["paper", "tiny"], choices=list(SIZES))
    p.add_argument("--batches", nargs="+", type=int, default=[8192, 32768])
    p.add_argument("--variants", nargs="+", default=VARIANTS, choices=VARIANTS)
    p.add_argument("--steps", type=int, default=3, help="timed steps per variant per round")
    p.add_argument("--rounds", type=int, default=5, help="interleaved rounds over all variants")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    p.add_argument("--device", default="cpu", help="cpu or cuda")
    p.add_argument("--eager", action="store_true", help="explicit variants without torch.compile")
    p.add_argument("--json", help="also write the results here")
    hidden = {"nargs": 3, "metavar": ("VARIANT", "SIZE", "BATCH"), "help": argparse.SUPPRESS}
    p.add_argument("--worker", **hidden)
    p.add_argument("--memory", **hidden)
    args = p.parse_args()
    if args.worker or args.memory:
        serve(args) if args.worker else peak_memory(args)
        return

    print(f"# bench_engine on {args.device}: {load_text()} at start")
    results = []
    for size in args.sizes:
        for batch in args.batches:
            res = run_config(args, size, batch)
            res["checks"] = report(res)
            results.append(res)
    print(f"\n{load_text()} at end")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)


if __name__ == "__main__":
    main()
