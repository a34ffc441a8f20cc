"""``autoint download blender|llff``: the official NeRF datasets, resumable and sha256-checked."""

from __future__ import annotations

from pathlib import Path

from rich.console import Console

from ..download import ARCHIVES, BASE_URL_ENV, download


def register(sub) -> None:
    p = sub.add_parser("download", help="download the NeRF Blender or LLFF scenes (resumable)")
    p.add_argument("dataset", choices=sorted(ARCHIVES))
    p.add_argument("--scenes", help="comma-separated scenes to unpack (default: all 8)")
    p.add_argument("--data-root", default="data", help="where nerf_synthetic/ etc. go")
    p.add_argument("--base-url", help=f"fetch BASE/<archive> from a mirror (or set {BASE_URL_ENV})")
    p.set_defaults(func=run)


def run(args) -> int:
    console = Console(stderr=True, highlight=False)
    scenes = (
        [s.strip().lower() for s in args.scenes.split(",") if s.strip()] if args.scenes else None
    )
    folders = download(args.dataset, scenes, Path(args.data_root), args.base_url, console.print)
    for folder in folders:
        print(folder)
    where = Path(args.data_root) / ARCHIVES[args.dataset].folder
    console.print(
        f"{len(folders)} {args.dataset} scene(s) in {where}: train one with --set "
        f"data.path={where}/<scene>, or all with autoint reproduce --data-root {args.data_root}"
    )
    return 0
