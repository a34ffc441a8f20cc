"""``autoint configs``: list the preset configs that ``train``/``experiment`` accept by name."""

from __future__ import annotations

import re

from rich.console import Console
from rich.table import Table

from ..presets import list_presets, presets_root


def register(sub) -> None:
    p = sub.add_parser("configs", help="list the preset configs (autoint train blender/lego)")
    p.set_defaults(func=run)


def summary(name: str) -> str:
    """What a preset is for: the first sentence of its leading comment, asides in brackets
    dropped."""
    lines = []
    with open(presets_root() / f"{name}.yaml", encoding="utf-8") as f:
        for line in f:
            if not line.startswith("#"):
                break
            lines.append(line.lstrip("#").strip())
    sentence = re.split(r"\.\s+(?=[A-Z])", " ".join(lines))[0].rstrip(".")  # not at "Eq. 8"
    return re.sub(r"\s*\([^()]* [^()]*\)", "", sentence)


def run(args) -> int:
    table = Table(title=f"preset configs ({presets_root()})", title_justify="left")
    table.add_column("name", no_wrap=True)
    table.add_column("what it is")
    for name in list_presets():
        table.add_row(name, summary(name))
    Console().print(table)
    Console(stderr=True).print("train one: autoint train NAME [--set data.path=DIR]")
    return 0
