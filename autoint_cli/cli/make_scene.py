"""``autoint make-scene``: write the built-in procedural scene as Blender / LLFF / DeepVoxels."""

from __future__ import annotations

import time
from pathlib import Path

from rich.console import Console

from ..data.builtin import make_scene
from ..errors import UserError
from . import int_in

CHOICES = {
    "blender": ("blender",),
    "llff": ("llff",),
    "deepvoxels": ("deepvoxels",),
    "both": ("blender", "llff"),
    "all": ("blender", "llff", "deepvoxels"),
}


def register(sub) -> None:
    p = sub.add_parser(
        "make-scene",
        help="render the built-in procedural scene to a dataset folder",
        description="Render the built-in procedural scene (analytic density and colour) with the "
        "reference volume renderer and write it in the real datasets' formats. One format is "
        "written into OUT itself, several into OUT/<format>/.",
    )
    p.add_argument("out", metavar="OUT", help="output folder")
    p.add_argument(
        "--format",
        choices=list(CHOICES),
        default="both",
        help="dataset format(s) to write (both: blender and llff)",
    )
    p.add_argument(
        "--size", type=int_in(8, 8192), default=64, help="image width in pixels (LLFF: 4:3)"
    )
    p.add_argument(
        "--views", type=int_in(1, 10000), default=20, help="train views (LLFF/DeepVoxels: all)"
    )
    p.add_argument(
        "--test-views", type=int_in(1, 10000), default=5, help="Blender val and test views each"
    )
    p.add_argument("--seed", type=int, default=0, help="seeds the camera poses")
    p.add_argument(
        "--samples", type=int_in(1, 65536), default=256, help="quadrature samples per ray"
    )
    p.add_argument("--force", action="store_true", help="write into a non-empty OUT")
    p.set_defaults(func=run)


def run(args) -> int:
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UserError(f"{out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not args.force:
        raise UserError(f"{out}: folder is not empty (use --force to write into it)")
    if args.size < 8 or args.size % 4:
        raise UserError(f"--size {args.size}: must be a multiple of 4, at least 8")
    for name in ("views", "test_views", "samples"):
        if getattr(args, name) < 1:
            raise UserError(f"--{name.replace('_', '-')} {getattr(args, name)}: must be >= 1")
    console = Console()
    start = time.perf_counter()
    try:
        folders = make_scene(
            out,
            CHOICES[args.format],
            size=args.size,
            views=args.views,
            test_views=args.test_views,
            seed=args.seed,
            n_samples=args.samples,
        )
    except OSError as e:  # disk full, file size limit: name the file (or at least OUT)
        raise UserError(
            f"{e.filename or out}: cannot write the scene ({e.strerror or e})"
        ) from None
    for fmt, folder in folders.items():
        console.print(f"[bold]{fmt}[/]: {folder}")
    console.print(f"rendered in {time.perf_counter() - start:.1f} s")
    return 0
