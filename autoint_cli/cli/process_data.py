"""``autoint process-data INPUT OUT``: your own photos or video → a scene folder (COLMAP through
pycolmap), with progress as rich bars on a terminal and as plain lines in a log."""

from __future__ import annotations

import signal
import sys
import time
from pathlib import Path

from rich.console import Console

from ..data.capture import process
from ..data.colmap import CAMERA_MODELS
from ..errors import UserError
from ..progress import Progress

FORMATS = {"llff": ("llff",), "transforms": ("transforms",), "both": ("llff", "transforms")}


def register(sub) -> None:
    from ..data.sfm import Settings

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
        help="COLMAP camera model shared by all images (OPENCV for wide lenses)",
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
    p.add_argument(
        "--threads", type=int, default=-1, help="COLMAP threads (-1: all cores, else 1 to 1024)"
    )
    first = Settings()
    p.add_argument(
        "--min-tri-angle",
        type=float,
        default=first.min_tri_angle,
        metavar="DEG",
        help="initial image pair's minimum triangulation angle, degrees (the first attempt)",
    )
    p.add_argument(
        "--max-features",
        type=int,
        default=first.max_features,
        metavar="N",
        help="SIFT features per image (the first attempt)",
    )
    p.add_argument(
        "--peak-threshold",
        type=float,
        default=round(first.peak_threshold, 5),
        metavar="T",
        help="SIFT peak threshold; lower finds fainter features (the first attempt)",
    )
    p.add_argument(
        "--no-retry",
        action="store_true",
        help="one attempt only; by default a run that registers under 90%% of the images is "
        "retried with the initial-pair angle halved down to 4°, then with twice the features, "
        "a lower peak threshold and (images under 1000 px) the images upsampled ×2",
    )
    p.add_argument("--verbose", action="store_true", help="show COLMAP's own log")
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
    from ..data.capture import Stopped, train_command
    from ..data.sfm import Settings

    if not 0 < args.min_tri_angle < 90:
        raise UserError(f"--min-tri-angle {args.min_tri_angle:g}: must be between 0 and 90")
    if not 100 <= args.max_features <= 1_000_000:
        raise UserError(f"--max-features {args.max_features}: must be 100 to 1000000")
    if not 0 < args.peak_threshold < 1:
        raise UserError(f"--peak-threshold {args.peak_threshold:g}: must be between 0 and 1")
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
            settings=Settings(args.min_tri_angle, args.max_features, args.peak_threshold),
            retry=not args.no_retry,
            verbose=args.verbose,
            progress=report,
            note=report.note,
        )
    except Stopped as e:
        report.close()
        name = signal.Signals(e.signum).name
        print(f"autoint: {name}: process-data stopped; {args.out} not written", file=sys.stderr)
        raise
    finally:
        report.close()
    k = cap.intrinsics[0]
    console.print(
        f"{args.out}: {len(cap.names)} views, {k.width}x{k.height}, focal {k.focal_x:.1f} px, "
        f"{len(cap.points)} sparse points ({time.perf_counter() - start:.0f} s); details in "
        f"{Path(args.out) / 'process_data.json'}; train on a CPU with: "
        + train_command(Path(args.out), cap, FORMATS[args.format]),
        markup=False,
        highlight=False,
        soft_wrap=True,
    )
    return 0
