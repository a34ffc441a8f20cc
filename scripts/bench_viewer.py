"""Frame times of ``autoint view`` along a fixed camera path, beside ``autoint render``'s.

The viewer's camera is driven through the scene's first ``--frames`` test poses as a moving
camera (each frame a new pose: the viewer renders at its preview size), then stops (the
viewer refines to full size). Each frame is timed as the viewer spends it: rays, render,
colours, JPEG encoding for the browser. The same poses are then written as a camera path and
rendered by ``autoint render --camera-path`` at the preview size and at full size. Prints
median and 95th percentile per setting and writes them as JSON with ``--out``.

    python scripts/bench_viewer.py runs/lego [--frames 40] [--size 400] [--out bench.json]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from autoint_cli.cli.main import main as autoint  # noqa: E402
from autoint_cli.fileio import write_json  # noqa: E402
from autoint_cli.rays.camera_path import camera_path_json  # noqa: E402
from autoint_cli.runs import open_run  # noqa: E402
from autoint_cli.viewer.cameras import c2w_to_viser, vertical_fov  # noqa: E402
from autoint_cli.viewer.server import ClientView, Target, Viewer  # noqa: E402


class Camera:
    """What the viewer reads of a browser's camera."""

    def __init__(self, fov: float, aspect: float):
        self.fov, self.aspect = fov, aspect
        self.wxyz, self.position = np.array([1.0, 0, 0, 0]), np.zeros(3)


class Client:
    """A browser the script drives: its camera, and the server's scene to send frames to."""

    def __init__(self, viewer: Viewer, camera: Camera):
        self.client_id, self.camera, self.scene = 0, camera, viewer.server.scene

    def atomic(self):
        return contextlib.nullcontext()


def percentiles(seconds: list[float]) -> dict:
    ms = np.asarray(seconds) * 1e3
    return {"median_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95))}


def drive(viewer: Viewer, poses: np.ndarray) -> tuple[list[dict], dict]:
    """Move the camera through ``poses`` (one frame each), then stop: (moving frames, the
    refined frame) with their sizes and seconds."""
    k = viewer.target.source.scene.intrinsics[0]
    camera = Camera(vertical_fov(k), k.width / k.height)
    view = ClientView(Client(viewer, camera))
    moving = []
    for pose in poses:
        camera.wxyz, camera.position = c2w_to_viser(pose)
        view.version += 1
        view.moved_at = time.perf_counter()
        start = time.perf_counter()
        assert viewer._render_for(view)
        moving.append({"seconds": time.perf_counter() - start, "size": viewer.stats.size})
    view.moved_at = 0.0  # the camera stops: refinement
    start = time.perf_counter()
    assert viewer._render_for(view)
    return moving, {"seconds": time.perf_counter() - start, "size": viewer.stats.size}


def render_times(run_folder: Path, poses, fov: float, size: tuple[int, int], fps: float) -> dict:
    """``autoint render --camera-path`` of ``poses`` at ``size`` (width, height): its stats."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench_path.json"
        write_json(path, camera_path_json(poses, fov, size[1], size[0], fps))
        out = Path(tmp) / "out"
        assert (
            autoint(["render", str(run_folder), "--camera-path", str(path), "--out", str(out)]) == 0
        )
        stats = json.loads((out / "stats.json").read_text())
    return {
        "mean_ms": stats["ms_per_frame_mean"],
        "std_ms": stats["ms_per_frame_std"],
        "size": list(size),
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("run")
    p.add_argument("--frames", type=int, default=40)
    p.add_argument("--size", type=int, help="full-size short side (default: the run's views')")
    p.add_argument("--out", help="write the results as JSON here")
    args = p.parse_args()
    run = open_run(args.run)
    viewer = Viewer(Target.of_run(run), "127.0.0.1", 0, args.size)
    try:
        scene = run.source.scene
        test = scene.splits["test"][: args.frames]
        poses = np.asarray(scene.poses)[np.asarray(test, int)]
        drive(viewer, poses[:3])  # warm-up: the preview size settles on measured frame times
        moving, refined = drive(viewer, poses)
    finally:
        viewer.stop()
    seconds = [f["seconds"] for f in moving]
    sizes = sorted({tuple(f["size"]) for f in moving})
    fov = math.degrees(vertical_fov(scene.intrinsics[0]))
    preview_size = max(sizes, key=lambda s: sum(tuple(f["size"]) == s for f in moving))
    result = {
        "run": str(run.folder),
        "step": run.step,
        "method": run.spec.describe(run.cfg),
        "frames": len(moving),
        "moving": {
            **percentiles(seconds),
            "fps_median": 1.0 / float(np.median(seconds)),
            "sizes": [list(s) for s in sizes],
        },
        "refined": {"ms": refined["seconds"] * 1e3, "size": list(refined["size"])},
        "autoint_render_preview": render_times(run.folder, poses, fov, preview_size, 24),
        "autoint_render_full": render_times(run.folder, poses, fov, tuple(refined["size"]), 24),
    }
    m, r = result["moving"], result["refined"]
    print(
        f"viewer, moving ({len(moving)} frames at {sizes}): median {m['median_ms']:.1f} ms, "
        f"p95 {m['p95_ms']:.1f} ms ({m['fps_median']:.1f} fps)\n"
        f"viewer, refined to {r['size'][0]}×{r['size'][1]}: {r['ms']:.0f} ms\n"
        f"autoint render at {preview_size}: "
        f"{result['autoint_render_preview']['mean_ms']:.1f} ms/frame; at full size "
        f"{result['autoint_render_full']['mean_ms']:.1f} ms/frame"
    )
    if args.out:
        write_json(args.out, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
