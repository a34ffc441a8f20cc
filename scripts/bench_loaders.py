"""Load time and peak memory of the scene loaders on the real datasets.

    python scripts/bench_loaders.py [--lego DIR] [--fern DIR]

Each case runs in a fresh subprocess so its RSS high-water mark (``ru_maxrss``) is its own; the
table also gives the RSS after imports (before loading) and the size of the loaded image array.
Defaults: the scenes under the data root (``datasets/``, as `autoint download` puts them).
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

CASES = [("lego", 1), ("lego", 2), ("lego", 8), ("fern", 8), ("fern", 4)]


def one(path: str, factor: int) -> dict:
    from autoint_cli.data import load_scene

    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    start = time.perf_counter()
    scene = load_scene(path, factor=factor)
    seconds = time.perf_counter() - start
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    k = scene.intrinsics[0]
    return {
        "seconds": seconds,
        "peak_mib": peak,
        "base_mib": base,
        "images_mib": scene.images.nbytes / 2**20,
        "shape": list(scene.images.shape),
        "H": scene.height,
        "W": scene.width,
        "focal": k.focal_x,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lego", default="datasets/nerf_synthetic/lego")
    ap.add_argument("--fern", default="datasets/nerf_llff_data/fern")
    ap.add_argument("--one", nargs=2, metavar=("PATH", "FACTOR"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        print(json.dumps(one(args.one[0], int(args.one[1]))))
        return
    paths = {"lego": args.lego, "fern": args.fern}
    print(f"{'scene':6} {'factor':>6} {'images':>22} {'load s':>7} {'peak RSS MiB':>13} "
          f"{'(base)':>7} {'array MiB':>10} {'focal':>10}")  # fmt: skip
    for name, factor in CASES:
        cmd = [sys.executable, __file__, "--one", paths[name], str(factor)]
        r = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)
        shape = "×".join(map(str, r["shape"]))
        print(
            f"{name:6} {factor:>6} {shape:>22} {r['seconds']:>7.2f} {r['peak_mib']:>13.0f} "
            f"{r['base_mib']:>7.0f} {r['images_mib']:>10.0f} {r['focal']:>10.4f}"
        )


if __name__ == "__main__":
    main()
