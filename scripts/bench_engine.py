#!/usr/bin/env python
"""Benchmark one training step of the grad network ∂Φ/∂x against the alternatives.

Variants (each measured in its own process, so peak memory is its own):
  explicit  this engine: forward-mode jets + memory-lean autograd Functions
  explicit-bf16  the same under torch.autocast(bfloat16)
  autograd  (a) the direct implementation: Φ forward, torch.autograd.grad(create_graph=True),
            then backward (double backward)
  jvp       (b) torch.func.jvp of Φ along e_t, then backward
  integral  (c) one training step of the integral network Φ itself (the FLOP floor of a grad
            step is 2× this)

Each step is forward + backward + Adam step on an MSE loss. Prints ms/step (the fastest timed
step over all rounds: robust to other load on the machine; glibc told to reuse freed blocks, as
`autoint train` does on CPU), peak memory (in a separate process with the default allocator:
RSS high-water mark above the RSS before the first full-size step; kernels are compiled on a
tiny batch before that) and the ratios. The explicit variants use the torch.compile-fused
elementwise kernels (`--eager` for the plain eager kernels).

    python scripts/bench_engine.py                 # paper size (117 → 10×256 Swish → 1)
    python scripts/bench_engine.py --sizes tiny --batches 8192
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

SIZES = {"paper": (117, 256, 10), "tiny": (117, 128, 6)}  # inputs, width, Linear layers
VARIANTS = ["explicit", "explicit-bf16", "autograd", "jvp", "integral"]


def rss_kib(field: str) -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field):
                return int(line.split()[1])
    raise RuntimeError(field)


def worker(variant: str, size: str, batch: int, steps: int, threads: int | None, mode: str) -> dict:
    """``mode`` 'time': the fastest of ``steps`` steps, glibc keeping freed blocks (see
    `keep_freed_memory`); 'memory': RSS high-water mark of 2 steps with the default allocator,
    which returns freed blocks, so RSS follows the live tensors."""
    import torch

    from autoint_cli.device import keep_freed_memory
    from autoint_cli.engine import IntegralNetwork, mlp

    if mode == "time":
        keep_freed_memory()
        steps = max(steps, 1)
    else:
        steps = 2

    if threads:
        torch.set_num_threads(threads)
    torch.manual_seed(0)
    d_in, width, layers = SIZES[size]
    net = IntegralNetwork(mlp(d_in, 1, width, layers, "swish"), d_in)
    opt = torch.optim.Adam(net.parameters(), lr=1e-4)
    x = torch.rand(batch, d_in)
    target = torch.rand(batch, 1)
    tangent = torch.zeros(batch, d_in)
    tangent[:, 0] = 1

    def grad_out():
        if variant == "explicit":
            return net.grad(x, (0,))
        if variant == "explicit-bf16":
            with torch.autocast("cpu", dtype=torch.bfloat16):
                return net.grad(x, (0,)).float()
        if variant == "autograd":
            xr = x.clone().requires_grad_(True)
            (g,) = torch.autograd.grad(net(xr).sum(), xr, create_graph=True)
            return g[:, :1]
        if variant == "jvp":
            return torch.func.jvp(net, (x,), (tangent,))[1]
        if variant == "integral":
            return net(x)
        raise ValueError(variant)

    def step():
        loss = (grad_out() - target).pow(2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    full = (x, target, tangent)
    x, target, tangent = (t[:64] for t in full)
    step()  # warm-up on a tiny batch: compiles the fused kernels (dynamic shapes) at no memory
    x, target, tangent = full
    base = rss_kib("VmRSS")
    times = []
    for i in range(steps + 1):
        t0 = time.perf_counter()
        step()
        if i:  # the first full-size step is a warm-up too
            times.append(time.perf_counter() - t0)
    if mode == "memory":
        return {"peak_mib": (rss_kib("VmHWM") - base) / 1024}
    out = {"variant": variant, "size": size, "batch": batch, "ms": 1e3 * min(times)}
    if variant == "explicit-bf16":  # derivative accuracy of bf16 against fp32
        with torch.no_grad():
            ref = net.grad(x[:4096], (0,))
            with torch.autocast("cpu", dtype=torch.bfloat16):
                low = net.grad(x[:4096], (0,)).float()
        out["bf16_rel_error"] = ((low - ref).norm() / ref.norm()).item()
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--sizes", nargs="+", default=["paper", "tiny"], choices=list(SIZES))
    p.add_argument("--batches", nargs="+", type=int, default=[8192, 32768])
    p.add_argument("--variants", nargs="+", default=VARIANTS, choices=VARIANTS)
    p.add_argument("--steps", type=int, default=5, help="timed steps per variant (after warm-up)")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    p.add_argument("--rounds", type=int, default=2, help="rounds over all variants (best kept)")
    p.add_argument("--eager", action="store_true", help="explicit variants without torch.compile")
    p.add_argument("--json", help="also write the results here")
    p.add_argument(
        "--worker", nargs=4, metavar=("VARIANT", "SIZE", "BATCH", "MODE"), help=argparse.SUPPRESS
    )
    args = p.parse_args()
    if args.worker:
        if not args.eager:
            from autoint_cli.engine.ops import set_compiled_kernels

            set_compiled_kernels(True)
        v, s, b, mode = args.worker
        print(json.dumps(worker(v, s, int(b), args.steps, args.threads, mode)))
        return

    results = []
    for size in args.sizes:
        for batch in args.batches:
            row = {}
            for _ in range(args.rounds):  # interleaved, so passing load hits every variant
                for v in args.variants:
                    r = run_worker(args, v, size, batch, "time")
                    if v not in row or r["ms"] < row[v]["ms"]:
                        row[v] = r
            for v in args.variants:  # memory: one process each, default allocator
                row[v]["peak_mib"] = run_worker(args, v, size, batch, "memory")["peak_mib"]
            results.extend(row.values())
            report(size, batch, row)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)


def run_worker(args, variant: str, size: str, batch: int, mode: str) -> dict:
    cmd = [
        sys.executable,
        __file__,
        "--worker",
        variant,
        size,
        str(batch),
        mode,
        "--steps",
        str(args.steps),
    ]
    cmd += ["--threads", str(args.threads)] if args.threads else []
    cmd += ["--eager"] if args.eager else []
    out = subprocess.run(cmd, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def report(size: str, batch: int, row: dict) -> None:
    d_in, width, layers = SIZES[size]
    print(f"\n## {size}: {d_in} inputs, {layers} Linear × {width}, Swish; batch {batch}")
    print("| variant | ms/step | peak MiB |")
    print("|---|---:|---:|")
    for v, r in row.items():
        print(f"| {v} | {r['ms']:.1f} | {r['peak_mib']:.0f} |")
    e = row.get("explicit")
    if not e:
        return
    lines = []
    if "integral" in row:
        lines.append(
            f"explicit / integral step (c): {e['ms'] / row['integral']['ms']:.2f}× "
            "(target ≤ 2.1×; FLOP floor 2×)"
        )
    if "autograd" in row:
        a = row["autograd"]
        lines.append(
            f"speed-up over autograd double backward (a): {a['ms'] / e['ms']:.2f}× (target ≥ 1.3×)"
        )
        lines.append(f"peak memory vs (a): {e['peak_mib'] / a['peak_mib']:.2f}× (target ≤ 0.6×)")
    if "jvp" in row:
        lines.append(
            f"speed-up over torch.func.jvp (b): {row['jvp']['ms'] / e['ms']:.2f}× (target ≥ 1.4×)"
        )
    if "explicit-bf16" in row:
        b = row["explicit-bf16"]
        lines.append(
            f"bf16 autocast speed-up: {e['ms'] / b['ms']:.2f}×, derivative relative "
            f"error vs fp32: {b['bf16_rel_error']:.2e}"
        )
    for line in lines:
        print(f"- {line}")


if __name__ == "__main__":
    main()
