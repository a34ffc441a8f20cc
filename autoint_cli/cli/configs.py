"""``autoint configs``: list the preset configs that ``train``/``experiment`` accept by name."""

from __future__ import annotations

from rich.console import Console
from rich.table import Table

from ..presets import aliases, describe, list_presets, presets_root


def register(sub) -> None:
    p = sub.add_parser(
        "configs",
        help="list the preset configs (autoint train blender/paper)",
        description="List the preset configs that autoint train and autoint experiment "
        "accept by name, each with its description and former names.",
    )
    p.set_defaults(func=run)


def run(args) -> int:
    table = Table(title=f"preset configs ({presets_root()})", title_justify="left")
    table.add_column("name", no_wrap=True)
    table.add_column("what it is")
    former = aliases()  # listed with the preset they name, not as presets of their own
    for name in list_presets():
        if name in former:
            continue
        also = sorted(a for a, target in former.items() if target == name)
        table.add_row(name + "".join(f"\n(also {a})" for a in also), describe(name))
    Console().print(table)
    Console(stderr=True).print(
        "train one: autoint train NAME [--data DIR] (DIR: e.g. datasets/nerf_synthetic/lego)"
    )
    return 0
