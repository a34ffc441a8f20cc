"""``autoint render RUN``: render a trained run with the integral networks."""

from __future__ import annotations

import copy
import dataclasses
import math
from pathlib import Path

from rich.console import Console

from .. import distributed
from ..errors import UserError
from ..evaluation.views import SPLITS, RenderRequest, render_split, split_views
from ..progress import Progress
from ..rays.camera_path import check_fps, parse_resolution, read_camera_path
from ..runs import open_run
from . import preflight


def register(sub) -> None:
    p = sub.add_parser(
        "render",
        help="render a trained run (PNG, depth EXR/PNG, MP4)",
        description="Render a trained run's views with its integral networks: PNG colours, "
        "depth EXR (with OpenImageIO) and PNG, stats.json; the path split and a camera path "
        "also an MP4. A camera path is a nerfstudio camera-path JSON (exported from its "
        "viewer) in the run's scene coordinates.",
    )
    p.add_argument("run", help="run folder (made by autoint train)")
    p.add_argument("--split", default="test", choices=SPLITS, help="views to render")
    p.add_argument(
        "--sections",
        type=int,
        help="N sections (default: the trained N; another N: the quantile sampler's posts, "
        "else uniform posts)",
    )
    p.add_argument("--every", type=int, default=1, help="render every k-th view")
    p.add_argument("--limit", type=int, help="render at most this many views (default: all)")
    p.add_argument(
        "--out", help="output folder (default: RUN/renders/<split>, <split>-N<k> for another N)"
    )
    p.add_argument(
        "--save-float",
        action="store_true",
        help="also write the float colours (rgb_XXX.npy, 7.7 MB per 800x800 view): a later "
        "eval reuses them instead of rendering again",
    )
    p.add_argument("--device", help="auto, cpu, cuda, mps (default: the run's)")
    p.add_argument(
        "--camera-path",
        metavar="FILE",
        help="render the frames of a nerfstudio camera-path JSON (camera_path list of "
        "camera_to_world + fov; render_height/width, fps) instead of --split, into "
        "RUN/renders/camera-path-<FILE's stem> with an MP4 (default: none)",
    )
    p.add_argument(
        "--resolution",
        metavar="WxH",
        help="camera path: frame size, e.g. 1280x720 (default: the file's render_width x "
        "render_height, else the scene's)",
    )
    p.add_argument(
        "--factor",
        type=float,
        help="camera path: divide the frame size by this, e.g. 2 (default: 1)",
    )
    p.add_argument(
        "--fps",
        type=float,
        help="camera path: video frame rate (default: the file's fps, else frames/seconds, "
        "else the run's render.fps)",
    )
    p.set_defaults(func=run)


MAX_SECTIONS = 256  # as field.n_sections


def check_range(flag: str, value: int | None, low: int, high: int | None = None) -> None:
    """A `UserError` unless the integer option is None or in low..high."""
    if value is not None and (value < low or (high is not None and value > high)):
        bound = f"in {low}..{high}" if high is not None else f"≥ {low}"
        raise UserError(f"{flag} {value}: must be {bound}")


def check_out(out: str | None, flag: str = "--out") -> None:
    """``--out`` must be a folder or creatable as one (`preflight.check_out`: no file, dangling
    link or loop where a folder goes, the nearest existing folder writable)."""
    if out is not None:
        preflight.check_out(Path(out), flag)


def run(args) -> int:
    with distributed.session():  # under torchrun the ranks share the views; rank 0 reports
        return render_run(args)


def render_run(args) -> int:
    if args.camera_path is not None:
        return render_camera_path(args)
    for flag in ("resolution", "factor", "fps"):
        if getattr(args, flag) is not None:
            raise UserError(f"--{flag}: needs --camera-path (a split renders at its own views)")
    console = Console(stderr=True)
    check_range("--sections", args.sections, 1, MAX_SECTIONS)
    check_range("--every", args.every, 1)
    check_range("--limit", args.limit, 1)
    check_out(args.out)
    run_ = open_run(args.run, args.device)
    views = split_views(run_.source, args.split, args.every, args.limit)
    if args.out is None:  # RUN/renders/<split>: a file or dangling link there is one line
        check_out(str(run_.render_folder(args.split, args.sections)), "")
    label = f"render {args.split}"
    with Progress(
        label, len(distributed.shard(views)), "views", console, distributed.is_main()
    ) as bar:
        res = run_.render(
            args.split, args.sections, every=args.every, limit=args.limit, out=args.out,
            save_float=args.save_float, progress=bar,
        )  # fmt: skip
    if not distributed.is_main():
        return 0
    s = res.stats
    console.print(
        f"rendered {s['views']} {args.split} view(s) at {s['width']}×{s['height']} "
        f"(step {run_.step}, {run_.spec.describe(run_.cfg, args.sections)}, "
        f"{s['evals_per_ray']} network evaluations/ray nominal, "
        f"{s['evals_per_ray_actual']:.1f} actual) in {s['ms_per_frame_mean']:.1f} ± "
        f"{s['ms_per_frame_std']:.1f} ms/frame on {run_.device} → {res.folder}"
    )
    if not s["depth_exr"]:
        console.print("note: depth EXRs skipped (OpenImageIO is not installed)")
    if (note := negative_note(s)) is not None:
        console.print(note, markup=False, highlight=False, soft_wrap=True)
    return 0


def check_frames_fit(path, height: int, width: int, args) -> None:
    """Every frame is kept for the video (float colours, depth, the encoder's bytes): refuse a
    frame size whose frames cannot fit in this machine's memory, naming where the size came
    from, before anything renders."""
    from ..budget import human, machine_bytes

    frames = len(range(0, len(path), args.every or 1)[: args.limit or None])
    # kept per frame: float colours, depth, the encoder's bytes; for the frame being
    # rendered: its rays (origins, directions, bounds) and outputs, about 48 bytes a pixel
    nbytes = height * width * (frames * (3 * 4 + 4 + 3) + 48)
    if nbytes > machine_bytes():
        where = "--resolution" if args.resolution else f"{path.source}: render_height/width"
        raise UserError(
            f"{where}: {width}x{height} × {frames} frame(s) needs about {human(nbytes)}; this "
            f"machine has {human(machine_bytes())} (give a smaller --resolution or --factor)"
        )


#: share of sections with ΔΦσ < 0 below which render says nothing. Measured (docs/
#: beyond-the-paper.md): the paper's method leaves 60-77 % and renders within 33-50 dB of its
#: training-time composite; field.negative_penalty brings lego_cpu to 0.6 %. So a run that used
#: the remedy stays quiet, and one that did not hears once what the clamp means.
NEGATIVE_QUIET = 0.01


def negative_note(stats: dict) -> str | None:
    """The one line about sections whose ΔΦσ < 0 (clamped to 0), or None below
    :data:`NEGATIVE_QUIET` of all sections (rays × N)."""
    n = stats.get("n_sections") or 0  # None for NeRF: no sections
    sections = stats["views"] * stats["width"] * stats["height"] * n
    share = (stats.get("negative_sections") or 0) / sections if sections else 0.0
    if share < NEGATIVE_QUIET:
        return None
    return (
        f"note: {share:.0%} of the sections had ΔΦσ < 0, rendered as 0: usual for AutoInt "
        "(the paper's method: 60-77 %, its renders within 33-50 dB of the training-time "
        "composite); `autoint eval RUN --consistency` measures this run, "
        "docs/beyond-the-paper.md (Training/rendering consistency) explains"
    )


def render_camera_path(args) -> int:
    """``--camera-path FILE``: the file's frames rendered as the run's render path is (frames,
    depth, MP4, stats.json), with the file's pose and intrinsics per frame instead."""
    console = Console(stderr=True)
    check_range("--sections", args.sections, 1, MAX_SECTIONS)
    check_range("--every", args.every, 1)
    check_range("--limit", args.limit, 1)
    if args.fps is not None:
        check_fps("--fps", args.fps)
    check_out(args.out)
    if args.resolution is not None:
        parse_resolution(args.resolution)
    if args.factor is not None and not (args.factor > 0 and math.isfinite(args.factor)):
        raise UserError(f"--factor {args.factor:g}: must be > 0")
    path = read_camera_path(args.camera_path)  # bad input fails before the run loads
    run_ = open_run(args.run, args.device)
    scene = run_.source.scene
    height, width = path.size((scene.height, scene.width), args.resolution, args.factor)
    check_frames_fit(path, height, width, args)
    # The path split of a copy of the run's rays: its render poses are the file's, its view 0
    # has the file's intrinsics (near/far, NDC and box stay the scene's).
    source = copy.copy(run_.source)
    source.scene = dataclasses.replace(
        scene,
        render_poses=path.poses,
        intrinsics=[path.intrinsics(height, width), *scene.intrinsics[1:]],
    )
    fps = args.fps or path.fps or run_.cfg.render.fps
    folder = (
        Path(args.out) if args.out else run_.folder / "renders" / f"camera-path-{path.source.stem}"
    )
    check_out(str(folder), "--out" if args.out else "")
    views = split_views(source, "path", args.every, args.limit)
    with Progress(
        "render camera path",
        len(distributed.shard(views)),
        "frames",
        console,
        distributed.is_main(),
    ) as bar:
        request = RenderRequest.for_run(
            run_.cfg, "path", every=args.every, limit=args.limit,
            options=run_.options(args.sections), save_float=args.save_float, fps=fps,
            step=run_.step,
        )  # fmt: skip
        res = render_split(run_.model, source, request, folder, run_.device, progress=bar)
    if not distributed.is_main():
        return 0
    s = res.stats
    console.print(
        f"rendered {s['views']} frame(s) of {path.source} at {width}×{height}, "
        f"{path.fov:g}° vertical fov, {fps:g} fps (step {run_.step}) in "
        f"{s['ms_per_frame_mean']:.1f} ms/frame on {run_.device} → {res.folder}/video.mp4"
    )
    return 0
