"""``autoint reproduce fig6`` and ``autoint reproduce consistency``: the studies that train and
evaluate their own runs here and write a table (the logic: `autoint_cli.reproduce.fig6`,
`autoint_cli.reproduce.consistency`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import UserError
from ..fileio import write_json
from ..paths import data_root
from ..reproduce import fig6, samplers
from ..reproduce.consistency import study
from ..reproduce.samplers import SAMPLERS, SCENES
from ..runs import SPEED_SECTIONS
from . import add_set_argument, int_in
from .preflight import check_out, check_trainings


def lego() -> Path:
    """lego under the data root (see `autoint download`)."""
    return data_root() / "nerf_synthetic" / "lego"


def register(sub) -> None:
    """The study parsers, as subcommands of ``autoint reproduce`` (``sub``: its subparsers)."""
    p = sub.add_parser(
        "fig6",
        help="Figure 6 at CPU scale: lego N=2..64 with/without the sampler, equal steps",
        description="Train AutoInt at every --sections N with and without the sampling network "
        "for --steps steps each (--parallel at a time, most expensive first), render every "
        "--every-th test view of each (runs with the sampler also with uniform posts) and write "
        "OUT/table.md (Fig. 6's layout beside the paper's rows), OUT/results.json and "
        "OUT/fig6.png. Finished run folders are reused. Plumbing smoke: autoint reproduce fig6 "
        "--scene builtin --steps 5 --sections 2 4",
    )
    p.add_argument("--steps", type=int_in(1), default=1000, help="training steps of every run")
    p.add_argument("--scene", choices=("lego", "builtin"), default="lego")
    p.add_argument(
        "--data", type=Path, help="the lego folder (default: DATA_ROOT/nerf_synthetic/lego)"
    )
    p.add_argument("--config", default="blender/cpu", help="preset name or YAML")
    p.add_argument(
        "--sections",
        type=int_in(1, 256),
        nargs="+",
        default=list(SPEED_SECTIONS),
        help="N to train",
    )
    p.add_argument("--every", type=int_in(1), default=8, help="evaluate every k-th test view")
    p.add_argument("--parallel", type=int_in(1), default=2, help="runs trained at the same time")
    p.add_argument(
        "--threads", type=int_in(0), default=1, help="torch threads per process (0: all)"
    )
    p.add_argument("--out", type=Path, help="output folder (default: runs/fig6_SCENE)")
    add_set_argument(p, "passed to every `autoint train`, e.g. --set train.lr=1e-3")
    p.add_argument("--dry-run", action="store_true", help="print the training commands only")
    p.add_argument("--eval-only", action="store_true", help="skip training, evaluate the runs")
    p.add_argument(
        "--replot", action="store_true", help="only redraw OUT/fig6.png from OUT/results.json"
    )
    p.add_argument("--worker", type=Path, help=argparse.SUPPRESS)  # phase 2 of one run
    p.set_defaults(func=run_fig6)

    c = sub.add_parser(
        "consistency",
        help="studies of the training/rendering mismatch: remedies, the N-agnostic sampler",
        description="remedies: the paper's method, field.negative_penalty=1.0 and "
        "field.integral_loss=true trained for the same --minutes of CPU time (1 thread), each "
        "with its share of sections with ΔΦσ < 0, grad-vs-integral render PSNR, test PSNR and "
        "steps. sampler: one quantile-sampler model (N drawn from --draw, --steps steps) "
        "rendered at every --sections N with its sampler and uniform posts, beside per-N paper "
        "samplers (--per-n: folder of N<k>_sampler runs, e.g. autoint reproduce fig6's OUT; "
        "else trained here). Writes OUT/table.md and OUT/results.json; run folders are reused.",
    )
    c.add_argument("study", choices=("remedies", "sampler"))
    c.add_argument("--scene", choices=("builtin", "lego"), default="builtin")
    c.add_argument(
        "--data", type=Path, help="the lego folder (default: DATA_ROOT/nerf_synthetic/lego)"
    )
    c.add_argument("--minutes", type=float, default=2.0, help="remedies: CPU-minutes per run")
    c.add_argument(
        "--sections",
        type=int_in(1, 256),
        nargs="+",
        help="remedies: one N (default: the config's); sampler: a list (default: 4 8 16 32 64)",
    )
    c.add_argument("--steps", type=int_in(1), default=500, help="sampler: steps per run")
    c.add_argument("--draw", type=int_in(1, 256), nargs=2, default=(4, 16), help="sampler: N range")
    c.add_argument(
        "--trained-n", type=int_in(1, 256), default=8, help="sampler: the model's default N"
    )
    c.add_argument(
        "--per-n", type=Path, help="sampler: folder with N<k>_sampler runs (else trained)"
    )
    c.add_argument("--every", type=int_in(1), default=8, help="every k-th test view")
    c.add_argument("--extra", nargs="*", default=[], help="remedies: more run folders in OUT")
    c.add_argument("--no-train", action="store_true", help="evaluate existing runs only")
    c.add_argument("--out", type=Path, help="output folder (default: runs/consistency_STUDY_SCENE)")
    c.set_defaults(func=run_consistency)

    s = sub.add_parser(
        "samplers",
        help="the samplers side by side at equal CPU time: PSNR, speed, posts",
        description="Train AutoInt with every --samplers sampler at every --sections N and "
        "--seeds seed on every --settings scene variant (lego_nobox: lego without the carved "
        "box, the paper's [near, far] = [2, 6]) for --minutes CPU-minutes each (1 thread, "
        "--parallel at a time), evaluate every --every-th test view of each in a worker "
        "(PSNR, ms/frame of fresh renders, evaluations per ray, surface-section width, posts of "
        "a few rays) and write OUT/table.md, OUT/results.json, OUT/psnr.png and OUT/posts.png. "
        "Finished run folders are reused. Plumbing smoke: autoint reproduce samplers "
        "--settings builtin --minutes 0.05 --sections 4 --seeds 0",
    )
    s.add_argument("--settings", nargs="+", choices=list(SCENES), default=["lego"])
    s.add_argument("--samplers", nargs="+", choices=list(SAMPLERS),
                   default=["uniform", "paper", "grid"], help="samplers to compare")  # fmt: skip
    s.add_argument("--sections", type=int_in(1, 256), nargs="+", default=[4, 8, 16, 32])
    s.add_argument("--seeds", type=int_in(0), nargs="+", default=[0, 1], help="train.seed values")
    s.add_argument("--minutes", type=float, default=2.0, help="CPU-minutes of training per run")
    s.add_argument(
        "--device",
        default="cpu",
        help="cpu or cuda (on a GPU --minutes are wall-clock minutes of the GPU)",
    )
    s.add_argument("--every", type=int_in(1), default=8, help="evaluate every k-th test view")
    s.add_argument("--parallel", type=int_in(1), default=2, help="runs trained at the same time")
    s.add_argument("--data-root", type=Path, help="where the scenes are (default: the data root)")
    s.add_argument("--posts-n", type=int_in(1, 256), help="N of the posts plot (default: middle)")
    s.add_argument("--out", type=Path, help="output folder (default: runs/samplers)")
    add_set_argument(s, "passed to every `autoint train`, e.g. --set train.lr=1e-3")
    s.add_argument("--eval-only", action="store_true", help="skip training, evaluate the runs")
    s.add_argument("--reevaluate", action="store_true", help="evaluate runs already evaluated")
    s.add_argument("--dry-run", action="store_true", help="print the training commands only")
    s.add_argument("--worker", type=Path, help=argparse.SUPPRESS)  # phase 2 of one run
    s.set_defaults(func=run_samplers)


def run_fig6(args) -> int:
    if args.worker:
        write_json(
            args.worker / fig6.ROW_FILE, fig6.evaluate(args.worker, args.every, args.threads)
        )
        return 0
    args.data = (args.data or lego()).resolve()
    args.out = (args.out or Path("runs") / f"fig6_{args.scene}").resolve()
    if args.replot:
        print(f"wrote {fig6.replot(args.out)}")
        return 0
    if args.dry_run:
        for n, sampler in fig6.plan(args.sections).values():
            print(" ".join(fig6.train_command(args, n, sampler)))
        return 0
    check_out(args.out)
    if not args.eval_only:
        runs = fig6.plan(args.sections).items()
        check_trainings({name: fig6.train_command(args, *run) for name, run in runs})
    print(fig6.fig6(args), flush=True)
    print(f"wrote {args.out / 'table.md'}, {args.out / 'results.json'}, {args.out / 'fig6.png'}")
    return 0


def run_consistency(args) -> int:
    if args.study == "remedies" and args.sections and len(args.sections) > 1:
        raise UserError(f"--sections {' '.join(map(str, args.sections))}: remedies takes one N")
    if args.minutes <= 0:
        raise UserError(f"--minutes {args.minutes}: must be > 0")
    if args.draw[0] > args.draw[1]:
        raise UserError(f"--draw {args.draw[0]} {args.draw[1]}: the first must be ≤ the second")
    args.data = (args.data or lego()).resolve()
    args.out = (args.out or Path("runs") / f"consistency_{args.study}_{args.scene}").resolve()
    check_out(args.out)
    if not args.no_train:
        check_trainings(consistency_trainings(args))
    print(study(args))
    return 0


def run_samplers(args) -> int:
    if args.worker:
        row = samplers.evaluate(args.worker, args.every, args.device)
        write_json(args.worker / samplers.ROW_FILE, row)
        return 0
    if args.minutes <= 0:
        raise UserError(f"--minutes {args.minutes}: must be > 0")
    args.data_root = (args.data_root or data_root()).resolve()
    args.out = (args.out or Path("runs") / "samplers").resolve()
    if args.dry_run:
        for r in samplers.plan(args):
            print(" ".join(samplers.train_command(args, *r)))
        return 0
    for setting in args.settings:  # the study's own words for a scene not downloaded
        scene = samplers.SCENES[setting][1]
        if scene != "builtin" and not (args.data_root / scene).is_dir():
            raise UserError(f"{args.data_root / scene}: not found (see `autoint download`)")
    check_out(args.out)
    if not args.eval_only:
        commands = {f"{r[0]}/{samplers.run_name(*r[1:])}": samplers.train_command(args, *r)
                    for r in samplers.plan(args)}  # fmt: skip
        check_trainings(commands)
    print(samplers.study(args), flush=True)
    out = args.out
    print(
        f"wrote {out / 'table.md'}, {out / 'results.json'}, {out / 'psnr.png'}, {out / 'posts.png'}"
    )
    return 0


def consistency_trainings(args) -> dict[str, list[str]]:
    """The ``autoint train`` commands of a consistency study, one of each kind it starts (the
    config and scene they share, and the flags that reach them: --sections, --minutes,
    --draw), for `check_trainings`."""
    from ..reproduce import consistency

    scene = consistency._scene(args)
    if args.study == "remedies":
        n_set = [f"field.n_sections={args.sections[0]}"] if args.sections else []
        budget = ["train.clock=cpu", f"train.max_minutes={args.minutes}"]
        runs = {name: [*n_set, *extra, *budget] for name, extra in consistency.REMEDIES.items()}
    else:
        lo, hi = args.draw
        draw = [f"field.train_sections_min={lo}", f"field.train_sections_max={hi}"]
        quantile = ["field.sampler=quantile", f"field.n_sections={args.trained_n}", *draw]
        runs = {"quantile": [*quantile, f"train.steps={args.steps}"]}
        if not args.per_n:
            sections = args.sections or consistency.SAMPLER_SECTIONS
            runs.update({f"N{n}_sampler": [f"field.n_sections={n}"] for n in sections})
    preset = consistency.SCENES[args.scene]
    return {
        name: ["autoint", "train", preset]
        + [a for item in [*scene, *extra, "device=cpu"] for a in ("--set", item)]
        for name, extra in runs.items()
    }
