"""Peak memory of ``autoint render`` and ``autoint eval`` against the number of views.

Views are rendered one at a time (`autoint_cli.evaluation.views`), so rendering or evaluating
100 views should peak at about the memory of 5. This writes the built-in scene as a Blender
folder at ``--size``² with ``--views-many`` test views, trains a tiny AutoInt for a few steps,
then runs ``render`` and ``eval`` over ``--views-few`` and ``--views-many`` test views, each in
its own subprocess, and prints each child's peak resident set (``ru_maxrss`` from ``wait4``)
and the many/few ratio.

Example::

    python scripts/bench_view_memory.py --size 400 --views-few 5 --views-many 100
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

TINY = [
    "field.n_sections=4", "field.samples_per_section=2", "field.width=16", "field.layers=2",
    "field.position_bands=3", "field.orientation_bands=1", "field.sampler.kind=uniform",
    "train.rays_per_step=256", "train.chunk=256", "train.steps=3", "train.val_every=0",
    "train.ckpt_every=3", "train.log_every=1", "render.chunk=65536", "train.clock=cpu",
]  # fmt: skip


def autoint(*args: str) -> list[str]:
    return [sys.executable, "-m", "autoint_cli", *args]


def peak_rss_mib(cmd: list[str]) -> float:
    """Run ``cmd`` to completion; its peak resident set in MiB (Linux: ru_maxrss is KiB)."""
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    err = proc.stderr.read().decode(errors="replace")
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{err[-2000:]}")
    return usage.ru_maxrss / 1024


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--size", type=int, default=400, help="image width = height in pixels")
    ap.add_argument("--views-few", type=int, default=5)
    ap.add_argument("--views-many", type=int, default=100)
    ap.add_argument("--samples", type=int, default=8, help="make-scene quadrature samples")
    ap.add_argument("--work", help="work folder (default: a temporary one)")
    args = ap.parse_args()
    if not 0 < args.views_few < args.views_many:
        ap.error("want 0 < --views-few < --views-many")
    with tempfile.TemporaryDirectory(prefix="autoint-view-memory-") as tmp:
        work = Path(args.work or tmp)
        scene, run = work / "scene", work / "run"
        if not (scene / "transforms_test.json").is_file():
            subprocess.run(
                autoint("make-scene", str(scene), "--format", "blender", "--size",
                        str(args.size), "--views", "4", "--test-views", str(args.views_many),
                        "--samples", str(args.samples), "--force"),
                check=True, stdout=subprocess.DEVNULL,
            )  # fmt: skip
        scene = scene / "blender" if (scene / "blender").is_dir() else scene
        sets = [f"data.path={scene}", *TINY]
        subprocess.run(
            autoint("train", "--run-dir", str(run), *[x for s in sets for x in ("--set", s)]),
            check=True, stdout=subprocess.DEVNULL,
        )  # fmt: skip
        rows = []
        commands = {
            "render": ["render", str(run), "--split", "test"],
            "eval": ["eval", str(run), "--lpips", "none", "--no-reuse"],
        }
        for name, extra in commands.items():
            peaks = []
            for n in (args.views_few, args.views_many):
                out = work / f"{name}-{n}"
                cmd = [*extra, "--out", str(out)]
                if name == "render":
                    cmd += ["--limit", str(n)]
                else:  # eval has no --limit: every k-th of the views_many test views
                    cmd += ["--every", str(args.views_many // n)]
                peaks.append(peak_rss_mib(autoint(*cmd)))
            rows.append((name, *peaks))
    print(f"peak RSS of the child, {args.size}×{args.size} test views")
    print(f"{'command':8} {args.views_few:>6} views {args.views_many:>6} views   ratio")
    for name, few, many in rows:
        print(f"{name:8} {few:>7.0f} MiB {many:>7.0f} MiB   {many / few:.2f}×")


if __name__ == "__main__":
    main()
