#!/usr/bin/env python
"""Integral rendering against a plain matmul, interleaved in one process (target: ≥ 70 %).

Rounds alternate: render ``--rays`` rays of a lego_cpu-sized field (shared trunk, 6 × 128 Swish,
N posts, no early termination) through the inference path, the same through the jet path it
replaced (orientation code encoded and multiplied at every post), and ``[rays × width]·[width ×
width]`` fp32 matmuls; every ratio is formed within a round (median, min–max over rounds).
FLOPs: the matmul FLOPs each path actually makes. With ``--threads 1`` the clock is this
thread's CPU time, so the figures hold on a loaded machine.

    python scripts/bench_render.py --rounds 5 --threads 1
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import torch

from autoint_cli.device import keep_freed_memory
from autoint_cli.engine import IntegralNetwork, Jet
from autoint_cli.rays import Rays
from autoint_cli.render.field import FieldConfig, RadianceField
from autoint_cli.render.model import RenderOptions, linear_flops
from autoint_cli.render.samplers.uniform import UniformConfig


def jet_path(self, x):  # the integral mode before the inference path: stream 0 of the jets
    return self.body(Jet.constant(x)).primal


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--rays", type=int, default=1024)
    p.add_argument("--sections", type=int, default=32)
    p.add_argument("--width", type=int, default=128)
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    keep_freed_memory()  # as `autoint render` does: large buffers reused, not page-faulted
    # One thread: CPU time of this thread, so other processes' load does not count (the matmul's
    # short calls and the long render would otherwise catch time slices unequally).
    clock = time.thread_time if args.threads == 1 else time.perf_counter
    print("load average {:.2f} {:.2f} {:.2f}, {} threads".format(*os.getloadavg(), args.threads))
    cfg = FieldConfig(n_sections=args.sections, width=args.width, layers=6, shared_trunk=True,
                      sampler=UniformConfig())  # fmt: skip
    field = RadianceField(cfg).eval()
    n, w = args.rays, args.width
    d = torch.nn.functional.normalize(torch.randn(n, 3) * 0.1 + torch.tensor([0, 0, 1.0]), dim=-1)
    rays = Rays(torch.tensor([0, 0, -4.0]) + 0.1 * torch.randn(n, 3), d, torch.full((n,), 2.0),
                torch.full((n,), 6.0), torch.zeros(n, 6))  # fmt: skip
    flops_jet = sum(linear_flops(net) for net in field.nets) * (args.sections + 1) * n
    flops = field.flops_per_ray(RenderOptions()) * n  # the inference path's orientation trick
    a, b = torch.randn(n, w), torch.randn(w, w)
    reps = max(1, round(flops / (2 * n * w * w)))  # matmuls of about the render's FLOPs
    inference = IntegralNetwork.forward

    def render(jet: bool) -> float:
        if jet:  # the integral mode before the inference path, orientation per post included
            IntegralNetwork.forward, phi = jet_path, RadianceField._phi
            RadianceField._phi = lambda self, r, t, dtype: self._evaluate(self._inputs(r, t), False)
        try:
            t0 = clock()
            with torch.no_grad():
                field.render_integral(rays, torch.ones(3))
            return (flops_jet if jet else flops) / (clock() - t0) / 1e9
        finally:
            if jet:
                IntegralNetwork.forward, RadianceField._phi = inference, phi

    def matmul() -> float:
        t0 = clock()
        for _ in range(reps):
            a @ b
        return reps * 2 * n * w * w / (clock() - t0) / 1e9

    render(False), render(True), matmul()  # warm-up
    rows = [(render(False), render(True), matmul()) for _ in range(args.rounds)]
    for name, k in (("inference path", 0), ("jet path", 1), ("plain matmul", 2)):
        print(f"{name}: {statistics.median(r[k] for r in rows):.1f} GFLOP/s (median)")
    for name, vals in (
        ("inference path / matmul (target ≥ 0.70)", [r[0] / r[2] for r in rows]),
        ("inference path / jet path", [r[0] / r[1] for r in rows]),
    ):
        print(f"{name}: {statistics.median(vals):.2f} ({min(vals):.2f}–{max(vals):.2f})")


if __name__ == "__main__":
    main()
