"""``autoint compare``: AutoInt at several N against NeRF on Blender/LLFF scenes, equal budget
each (the logic: `autoint_cli.reproduce.compare`)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ..errors import UserError
from ..fileio import write_json
from ..reproduce.compare import (
    BUILTIN,
    CPU_PRESETS,
    NERF_ROWS,
    Settings,
    compare,
    evaluate,
    methods,
    overrides,
    parse_also,
    scene_format,
    scene_name,
    time_frames,
)
from ..reproduce.compare_seeds import merge
from . import add_set_argument
from .preflight import check_out, check_trainings


def register(sub) -> None:
    p = sub.add_parser(
        "compare",
        help="AutoInt N=8/16/32 against NeRF and NeRF + occupancy grid, the same budget each",
        description="Train AutoInt at each --sections N (with each of --samplers), vanilla NeRF "
        "and NeRF with an occupancy grid for the same budget (--minutes of --clock) on each "
        "scene, render a subset of the test views (PSNR, SSIM, LPIPS, evaluations per ray), "
        "score snapshots at every tenth of the budget (time to quality) and time one frame per "
        "method in --rounds interleaved rounds. Writes OUT/results.json, OUT/table.md (the "
        "Pareto front of speed against PSNR starred), OUT/frontier.png and OUT/curves.png and "
        "prints the table with the targets. Finished run folders are reused, and their scores "
        "where nothing changed. Plumbing smoke: autoint compare builtin --minutes 0.1",
    )
    p.add_argument("scenes", nargs="*", metavar="SCENE", help="Blender or LLFF folders, or builtin")
    p.add_argument("--minutes", type=float, default=30.0, help="training budget per method")
    p.add_argument(
        "--clock",
        choices=("cpu", "wall"),
        help="what --minutes counts (default: cpu; wall on a GPU, whose time is the wall time)",
    )
    p.add_argument("--device", default="cpu", help="cpu or cuda: where methods train and render")
    p.add_argument(
        "--config",
        help="preset name or YAML (default: blender/cpu, llff/cpu; builtin: blender/builtin_cpu)",
    )
    p.add_argument("--sections", type=int, nargs="+", default=[8, 16, 32], help="AutoInt N")
    p.add_argument(
        "--samplers",
        nargs="+",
        default=[],
        metavar="SAMPLER",
        help="AutoInt at each N with each of these samplers, e.g. --samplers paper uniform "
        "occupancy (default: the preset's sampler only)",
    )
    p.add_argument(
        "--also",
        action="append",
        default=[],
        metavar="SAMPLER@N",
        help="also train AutoInt at N sections with SAMPLER (uniform, paper, grid, "
        "hierarchical), e.g. --also grid@8 (repeatable; default: none)",
    )
    p.add_argument(
        "--baselines",
        nargs="*",
        choices=tuple(NERF_ROWS),
        default=list(NERF_ROWS),
        metavar="ROW",
        help=f"the NeRF rows to train: {', '.join(NERF_ROWS)} (vanilla coarse + fine, and with "
        "an occupancy grid); none: AutoInt only",
    )
    p.add_argument("--no-nerf", action="store_true", help="no NeRF row (--baselines with none)")
    p.add_argument(
        "--every",
        type=int,
        default=0,
        help="render every k-th test view (0: the k giving at least 8 views, or all there are)",
    )
    p.add_argument("--rounds", type=int, default=3, help="interleaved timing rounds")
    p.add_argument("--parallel", type=int, default=4, help="processes at a time (train, render)")
    p.add_argument("--threads", type=int, default=1, help="torch threads per process (0: all)")
    p.add_argument("--lpips", choices=("alex", "none"), default="alex", help="LPIPS backbone")
    p.add_argument(
        "--out", type=Path, help="output folder (default: runs/compare_SCENE; several: OUT/SCENE)"
    )
    add_set_argument(p, "passed to every `autoint train`, e.g. --set train.lr=1e-3")
    p.add_argument("--eval-only", action="store_true", help="skip training, render the runs")
    p.add_argument(
        "--merge",
        type=Path,
        nargs="+",
        metavar="OUT",
        help="print finished compare outputs (scenes × seeds, e.g. --set train.seed=1) as one "
        "table per scene: PSNR mean [min–max] over seeds, and the frontier's target per seed "
        "(default: none: train and compare)",
    )
    p.add_argument("--worker", type=Path, help=argparse.SUPPRESS)  # phase 2 of one run
    p.add_argument("--timing", type=Path, nargs="+", help=argparse.SUPPRESS)  # phase 3
    p.set_defaults(func=run)


def run(args) -> int:
    if args.worker:
        row = evaluate(args.worker, args.every, args.threads, args.lpips, args.device)
        write_json(args.worker / "compare_row.json", row)
        return 0
    if args.timing:
        print(json.dumps(time_frames(args.timing, args.rounds, args.threads, args.device)))
        return 0
    if args.merge:
        print(merge(args.merge), end="")
        return 0
    if not args.scenes:
        raise UserError("SCENE: give at least one scene folder, or builtin")
    for flag in ("minutes", "rounds", "parallel"):
        if getattr(args, flag) <= 0:
            raise UserError(f"--{flag} {getattr(args, flag)}: must be > 0")
    if args.every < 0:
        raise UserError(f"--every {args.every}: must be ≥ 0 (0: at least 8 views)")
    for sampler in args.samplers:
        parse_also(f"{sampler}@1")  # the one check of a sampler's name
    if min(args.sections) < 1:
        raise UserError(f"--sections {min(args.sections)}: must be ≥ 1")
    clock = args.clock or ("wall" if args.device.startswith("cuda") else "cpu")
    s = Settings(
        args.minutes, clock, args.config, tuple(args.sections),
        () if args.no_nerf else tuple(dict.fromkeys(args.baselines)),
        args.every, args.rounds, args.parallel, args.threads, args.lpips, args.overrides,
        args.eval_only, tuple(parse_also(a) for a in args.also), tuple(args.samplers),
        args.device,
    )  # fmt: skip
    outs = {scene: out_folder(args, scene) for scene in args.scenes}
    for scene, out in outs.items():  # every scene, flag and training before OUT is made
        check_out(out)
        if not s.eval_only:
            check_trainings(train_commands(scene, out, s))
    for scene, out in outs.items():
        print(compare(scene, out.resolve(), s), flush=True)
    return 0


def out_folder(args, scene: str) -> Path:
    """OUT of one scene: ``--out`` (several scenes: ``--out``/SCENE), else runs/compare_SCENE."""
    if args.out is None:
        return Path("runs") / f"compare_{scene_name(scene)}"
    return args.out if len(args.scenes) == 1 else args.out / scene_name(scene)


def train_commands(scene: str, out: Path, s: Settings) -> dict[str, list[str]]:
    """Method → the ``autoint train`` command `compare` will run for it on ``scene``."""
    config = s.config or CPU_PRESETS[BUILTIN if scene == BUILTIN else scene_format(scene)]
    commands = {}
    for name, extra in methods(s.sections, s.baselines, s.also, s.samplers).items():
        cmd = ["autoint", "train", config, "--run-dir", str(out / name)]
        commands[name] = cmd + [a for item in overrides(scene, s, extra) for a in ("--set", item)]
    return commands
