#!/usr/bin/env python
"""First (decode + cache write) against second (cache hit) load of a Blender scene.

Each load runs in a fresh process against a private cache folder (``AUTOINT_CACHE``), emptied at
the start of every round, so a round is one cold decode and one hit; prints each round, the
medians and the machine load.

    python scripts/bench_scene_cache.py [--scene DIR] [--factor 8] [--rounds 2]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile

LOAD = (
    "import sys, time; from autoint_cli.data.blender import load_blender;"
    " t0, c0 = time.perf_counter(), time.process_time();"
    " load_blender(sys.argv[1], factor=int(sys.argv[2]), keep_alpha=True);"
    " print(time.perf_counter() - t0, time.process_time() - c0)"
)


def timed_load(scene: str, factor: int, cache: str) -> tuple[float, float]:
    """(wall, CPU) seconds of one load in a fresh process."""
    env = {**os.environ, "AUTOINT_CACHE": cache, "AUTOINT_SCENE_CACHE": "1"}
    cmd = [sys.executable, "-c", LOAD, scene, str(factor)]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    wall, cpu = out.stdout.split()[-2:]
    return float(wall), float(cpu)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--scene", default="datasets/nerf_synthetic/lego")
    p.add_argument("--factor", type=int, default=8)
    p.add_argument("--rounds", type=int, default=2)
    args = p.parse_args()
    print("load average {:.2f} {:.2f} {:.2f} at start".format(*os.getloadavg()))
    cache = tempfile.mkdtemp(prefix="autoint-cache-bench-")
    first, second = [], []
    try:
        for r in range(args.rounds):
            shutil.rmtree(cache, ignore_errors=True)
            first.append(timed_load(args.scene, args.factor, cache))
            second.append(timed_load(args.scene, args.factor, cache))
            (w1, c1), (w2, c2) = first[-1], second[-1]
            print(f"round {r + 1}: first load {w1:.2f} s ({c1:.2f} s CPU), "
                  f"second load {w2:.2f} s ({c2:.2f} s CPU)")  # fmt: skip
    finally:
        shutil.rmtree(cache, ignore_errors=True)
    med = [statistics.median(v[i] for v in runs) for runs in (first, second) for i in (0, 1)]
    print(f"median first {med[0]:.2f} s ({med[1]:.2f} s CPU; decode in threads + cache write), "
          f"second {med[2]:.2f} s ({med[3]:.2f} s CPU; cache hit; target ≤ 3 s)")  # fmt: skip
    print("load average {:.2f} {:.2f} {:.2f} at end".format(*os.getloadavg()))


if __name__ == "__main__":
    main()
