"""``autoint download blender|llff``: the official NeRF datasets, resumable and sha256-checked,
with progress as a live bar on a terminal and as plain lines in a log."""

from __future__ import annotations

from pathlib import Path

from rich.console import Console
from rich.progress import (
    BarColumn,
    DownloadColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeRemainingColumn,
    TransferSpeedColumn,
)

from ..download import ARCHIVES, BASE_URL_ENV, LineMeter, download
from ..paths import data_root


def register(sub) -> None:
    p = sub.add_parser(
        "download",
        help="download the NeRF Blender or LLFF scenes (resumable)",
        description="Download the official NeRF dataset archive (nerf_synthetic or "
        "nerf_llff_data), check its sha256 and unpack the chosen scenes under --data-root. "
        "An interrupted download resumes; unpacked scenes are kept.",
    )
    p.add_argument("dataset", choices=sorted(ARCHIVES), help="which dataset")
    p.add_argument("--scenes", help="comma-separated scenes to unpack (default: all 8)")
    p.add_argument(
        "--data-root",
        help="where nerf_synthetic/ etc. go (default: $AUTOINT_DATA, else datasets)",
    )
    p.add_argument(
        "--base-url",
        help=f"fetch BASE/<archive> from a mirror (or set {BASE_URL_ENV}; default: the NeRF "
        "authors' Google Drive)",
    )
    p.add_argument(
        "--forget-checksum",
        action="store_true",
        help="drop the archive's recorded sha256 and record the current archive's instead",
    )
    p.set_defaults(func=run)


class BarMeter:
    """A rich progress bar for one transfer (``unit`` "bytes": size, rate, time left;
    "files": done of total), the terminal counterpart of `LineMeter`."""

    def __init__(self, console: Console, label: str, total, unit: str, done: int = 0):
        counts = [DownloadColumn(), TransferSpeedColumn()] if unit == "bytes" else []
        self.progress = Progress(
            TextColumn(label),
            BarColumn(),
            *(counts or [MofNCompleteColumn()]),
            TimeRemainingColumn(),
            console=console,
        )
        self.task = self.progress.add_task(label, total=total, completed=done)
        self.progress.start()

    def update(self, done: int) -> None:
        self.progress.update(self.task, completed=done)

    def close(self) -> None:
        self.progress.stop()


def run(args) -> int:
    console = Console(stderr=True, highlight=False)

    def say(text: str) -> None:
        console.print(text, markup=False, soft_wrap=True)  # one line each

    def meter(label, total, unit, done=0):
        if console.is_terminal:
            return BarMeter(console, label, total, unit, done)
        return LineMeter(say, label, total, unit, done)

    scenes = (
        [s.strip().lower() for s in args.scenes.split(",") if s.strip()] if args.scenes else None
    )
    args.data_root = args.data_root or str(data_root())  # here: a bad $AUTOINT_DATA is one line
    root = Path(args.data_root)
    folders = download(args.dataset, scenes, root, args.base_url, say, meter, args.forget_checksum)
    for folder in folders:
        print(folder)
    where = root / ARCHIVES[args.dataset].folder
    say(
        f"{len(folders)} {args.dataset} scene(s) in {where}: train one with --set "
        f"data.path={where}/<scene>, or all with autoint reproduce --data-root {args.data_root}"
    )
    return 0
