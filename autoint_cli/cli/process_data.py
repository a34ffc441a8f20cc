"""``autoint process-data INPUT OUT``: your own photos or video → a scene folder (COLMAP through
pycolmap), with progress as rich bars on a terminal and as plain lines in a log."""

from __future__ import annotations

import time
from pathlib import Path

from rich.console import Console

from ..data.capture import process
from ..data.colmap import CAMERA_MODELS
from ..errors import UserError
from ..progress import Progress

FORMATS = {"llff": ("llff",), "transforms": ("transforms",), "both": ("llff", "transforms")}


def register(sub) -> None:
    p = sub.add_parser(
        "process-data",
        help="camera poses for your own photos or video (COLMAP), as an LLFF or transforms.json "
        "scene",
        description="Run COLMAP (SIFT features, matching, incremental mapping; CPU) on a folder "
        "of images or on frames of a video, undistort the images where the camera model has "
        "distortion, and write OUT as an LLFF folder (poses_bounds.npy) and/or a "
        'transforms.json scene. Needs pycolmap: pip install "autoint[capture]". OUT appears '
        "only when everything succeeded.",
    )
    p.add_argument("input", metavar="INPUT", help="folder of images, or a video file")
    p.add_argument("out", metavar="OUT", help="output scene folder (new or empty)")
    p.add_argument("--format", choices=list(FORMATS), default="both", help="what to write")
    p.add_argument(
        "--camera-model",
        choices=CAMERA_MODELS,
        default="SIMPLE_RADIAL",
        help="COLMAP camera model shared by all images (default SIMPLE_RADIAL; OPENCV for wide "
        "lenses)",
    )
    p.add_argument(
        "--matcher",
        choices=("auto", "exhaustive", "sequential"),
        default="auto",
        help="image pairs to match: all (exhaustive) or neighbours in name order (sequential); "
        "auto: sequential for a video, else exhaustive",
    )
    p.add_argument(
        "--downscale",
        type=int,
        nargs="+",
        default=[],
        metavar="F",
        help="also write images_F/ downscaled by each F (e.g. 2 4 8; default: none)",
    )
    p.add_argument("--frames", type=int, default=100, help="video: frames to extract (evenly)")
    p.add_argument(
        "--sharpest",
        action="store_true",
        help="video: take the sharpest frame of each window (variance of the Laplacian), not "
        "its centre",
    )
    p.add_argument(
        "--colmap-model",
        metavar="DIR",
        help="convert this COLMAP sparse model (cameras/images/points3D .bin or .txt) of INPUT's "
        "images instead of running structure from motion (default: run it)",
    )
    p.add_argument("--threads", type=int, default=-1, help="COLMAP threads (-1: all cores)")
    p.set_defaults(func=run)


#: what each phase counts
UNITS = {"frames": "frames", "matching": "pairs", "features": "images", "mapping": "images"}


class Reporter:
    """``progress(phase, done, total)`` of the data layer as one :class:`Progress` display per
    phase (a rich bar on a terminal, plain lines elsewhere); ``note`` prints above it."""

    def __init__(self, console: Console):
        self.console = console
        self.phase: str | None = None
        self.bar: Progress | None = None
        self.sequential = False  # matching counts images, not pairs

    def __call__(self, phase: str, done: int, total: int) -> None:
        if phase != self.phase or self.bar is None:
            self.close()
            unit = UNITS.get(phase, "images" if phase != "writing poses" else "files")
            if phase == "matching" and self.sequential:
                unit = "images"
            self.phase, self.bar = phase, Progress(phase, total, unit, console=self.console)
        if total and total != self.bar.total:
            self.bar.add_total(total - self.bar.total)
        if done > self.bar.done:
            self.bar.advance(done - self.bar.done)

    def note(self, text: str) -> None:
        self.console.print(f"note: {text}", markup=False, highlight=False, soft_wrap=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def run(args) -> int:
    if any(f < 2 for f in args.downscale):
        raise UserError(f"--downscale {' '.join(map(str, args.downscale))}: factors must be >= 2")
    if args.frames < 3:
        raise UserError(f"--frames {args.frames}: must be >= 3")
    console = Console(stderr=True, highlight=False)
    report = Reporter(console)
    report.sequential = args.matcher == "sequential" or (
        args.matcher == "auto" and Path(args.input).is_file()
    )
    start = time.perf_counter()
    try:
        cap = process(
            Path(args.input),
            Path(args.out),
            formats=FORMATS[args.format],
            camera_model=args.camera_model,
            matcher=args.matcher,
            downscales=sorted(set(args.downscale)),
            frames=args.frames,
            sharpest=args.sharpest,
            colmap_model=Path(args.colmap_model) if args.colmap_model else None,
            threads=args.threads,
            progress=report,
            note=report.note,
        )
    finally:
        report.close()
    k = cap.intrinsics[0]
    console.print(
        f"{args.out}: {len(cap.names)} views, {k.width}x{k.height}, focal {k.focal_x:.1f} px, "
        f"{len(cap.points)} sparse points ({time.perf_counter() - start:.0f} s); train with "
        f"autoint train --set data.path={args.out}",
        markup=False,
        highlight=False,
        soft_wrap=True,
    )
    return 0
