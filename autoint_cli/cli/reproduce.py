"""``autoint reproduce``: the paper's Tables 1–2 and Fig. 6 as independent `autoint train` runs,
listed (``--dry-run``), run here (``--launcher local``) or written as a SLURM job array; its
subcommands ``fig6`` and ``consistency`` are studies run here (`reproduce_studies`)."""

from __future__ import annotations

import shlex
from pathlib import Path

from rich.console import Console

from ..config import load_config
from ..errors import UserError
from ..paths import data_root
from ..presets import resolve_config
from ..reproduce import (
    PARTS,
    SlurmOptions,
    collect_commands,
    plan,
    run_local,
    summary,
    write_slurm,
)
from ..reproduce.launch import GPU_REQUESTS, run_eval
from ..reproduce.plan import table_methods
from ..training.config import RunConfig
from . import add_set_argument, int_in, reproduce_studies


def register(sub) -> None:
    p = sub.add_parser(
        "reproduce",
        help="plan/run the paper's Tables 1-2 and Fig. 6 (dry run, local processes or SLURM)",
        description="The paper's Tables 1-2 and Fig. 6 as independent autoint train runs: "
        "list them (--dry-run, also without --launcher), train them here (--launcher local) "
        "or write a SLURM job array (--launcher slurm); then the eval commands that collect "
        "the tables. The subcommands fig6 and consistency are studies that train, evaluate and "
        "tabulate their own runs here (see autoint reproduce fig6 --help).",
    )
    reproduce_studies.register(
        p.add_subparsers(
            dest="study_command",
            metavar="STUDY",
            help="a study beside the paper tables: fig6 or consistency (none: the tables)",
        )
    )
    p.add_argument("--parts", help=f"comma-separated, of {', '.join(PARTS)} (default: all)")
    p.add_argument(
        "--scenes",
        help="comma-separated scene names (lego, fern, ...), blender or llff for a whole table, "
        "or builtin: the built-in scene in both formats (default: the 16 paper scenes)",
    )
    methods = ", ".join(table_methods())
    p.add_argument("--methods", help=f"table methods, of {methods} (default: all)")
    p.add_argument(
        "--scale",
        choices=("paper", "cpu"),
        default="paper",
        help="paper: the published settings (GPU days); cpu: small runs of the same methods",
    )
    p.add_argument(
        "--data-root",
        help="folder holding nerf_synthetic/ and nerf_llff_data/ (see `autoint download`; "
        "default: $AUTOINT_DATA, else datasets)",
    )
    p.add_argument("--out", help="folder of the run folders (default: runs/reproduce-SCALE)")
    add_set_argument(p, "passed to every `autoint train`, e.g. --set train.steps=3")
    p.add_argument("--dry-run", action="store_true", help="list the runs and do nothing")
    p.add_argument(
        "--launcher",
        choices=("local", "slurm"),
        help="run here, or write a job array (default: none, list the runs)",
    )
    p.add_argument(
        "--parallel", type=int_in(1), default=1, help="local: runs at once; slurm: %%limit"
    )
    p.add_argument("--gpus-per-task", type=int_in(1, 1024), default=1, help="slurm: GPUs per run")
    p.add_argument(
        "--cpus-per-task", type=int_in(1, 4096), default=8, help="slurm: CPU cores per run"
    )
    p.add_argument(
        "--gpu-request",
        choices=GPU_REQUESTS,
        default="gpus-per-task",
        help="slurm: ask for a run's GPUs as --gpus-per-task=K (needs select/cons_tres) or "
        "--gres=gpu:K",
    )
    p.add_argument("--time", default="3-00:00:00", help="slurm: time limit per task")
    p.add_argument("--partition", help="slurm: partition (default: the cluster's)")
    p.add_argument(
        "--sbatch",
        action="append",
        default=[],
        metavar="OPTION",
        help="slurm: extra #SBATCH line (repeatable; default: none)",
    )
    p.add_argument(
        "--lpips", choices=("alex", "vgg", "none"), default="alex", help="eval: LPIPS backbone"
    )
    p.add_argument("--every", type=int_in(1), default=1, help="eval: every k-th test view")
    p.set_defaults(func=run)


def run(args) -> int:
    console = Console(stderr=True, highlight=False, soft_wrap=True)
    if args.parallel < 1:
        raise UserError(f"--parallel {args.parallel}: must be ≥ 1")
    out = Path(args.out or f"runs/reproduce-{args.scale}")
    args.data_root = args.data_root or str(data_root())  # here: a bad $AUTOINT_DATA is one line
    runs = plan(
        args.scenes, args.methods, args.parts, args.scale, args.data_root, str(out), args.overrides
    )
    if not runs:
        raise UserError("--scenes/--parts: no run selected (Fig. 6 needs lego)")
    _check_configs(runs)
    missing = [(r, why) for r in runs if (why := r.missing_data())]
    for r, why in missing:
        console.print(f"missing data: {r.folder}: {why}")
    if missing:
        hints = [
            f"autoint download {d} --scenes "
            + ",".join(sorted({r.scene for r, _ in missing if r.dataset == d}))
            + f" --data-root {args.data_root}"
            for d in sorted({r.dataset for r, _ in missing})
        ]
        console.print(
            f"{len(missing)} of {len(runs)} runs lack their data; get it with: " + " ; ".join(hints)
        )
    ready = [r for r in runs if not r.missing_data()]
    eval_args = ["--lpips", args.lpips, "--every", str(args.every)]
    collect = collect_commands(runs, out, eval_args)

    if args.dry_run or not args.launcher:
        print(summary(runs))
        for i, r in enumerate(runs):
            name = f"{r.dataset}/{r.scene}/{r.method}"
            state = "no data" if r.missing_data() else r.state()
            print(f"{i:3d}  {'+'.join(r.parts):12s} {name:34s} {r.folder}  [{state}]")
        print(f"first command: autoint train {shlex.join(runs[0].train_args())}")
        _print_collect(collect)
        if not args.dry_run:
            console.print("nothing run: pass --launcher local or --launcher slurm")
        return 0
    if not ready:
        raise UserError(f"--data-root {args.data_root}: no selected run has its data")

    if args.launcher == "slurm":
        opts = SlurmOptions(
            args.gpus_per_task,
            args.cpus_per_task,
            args.time,
            args.partition,
            args.parallel if args.parallel > 1 else None,
            tuple(args.sbatch),
            gpu_request=args.gpu_request,
        )
        runs_file, script = write_slurm(ready, out / "slurm", opts)
        console.print(f"wrote {runs_file} ({len(ready)} runs, one per array task) and {script}")
        print(f"sbatch {script}")
        console.print("re-submit the same script to resume; when all tasks are done, collect:")
        _print_collect(collect)
        return 0

    console.print(f"{summary(runs)}; training {len(ready)} here, {args.parallel} at a time")
    failed = run_local(ready, args.parallel, console.print)
    rc = 0
    for part, command in collect.items():
        members = [r for r in runs if part in r.parts]
        if any(r.state() != "done" for r in members):
            console.print(f"{part}: not all runs trained; collect later with:")
            _print_collect({part: command})
            rc = 1
        elif run_eval(command) != 0:
            rc = 1
    return 1 if failed else rc


def _print_collect(commands: dict[str, list]) -> None:
    for command in commands.values():
        print(f"autoint {shlex.join(command)}")


def _check_configs(runs) -> None:
    """Every run's config with its --set items, checked before anything is written or
    launched: a bad key or value is one line now, not one failure per task later."""

    checked = set()
    for r in runs:
        key = (str(r.config), tuple(r.overrides))
        if key not in checked:
            checked.add(key)
            load_config(RunConfig, resolve_config(str(r.config)), list(r.overrides))
