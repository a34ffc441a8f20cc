"""``autoint`` — the command-line entry point.

Each subcommand lives in its own module under ``autoint_cli.cli`` and exposes
``register(subparsers)``, which adds its parser and sets ``func`` to the function to run.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from .. import __version__
from ..errors import UserError

# Subcommand modules, in the order ``autoint --help`` lists them.
COMMANDS = [
    "demo",
    "train",
    "render",
    "eval",
    "experiment",
    "make_scene",
    "scene_info",
    "setup_metrics",
    "reproduce",
    "download",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="autoint",
        description="Fast neural volume rendering by automatic integration (AutoInt).",
    )
    parser.add_argument("--version", action="version", version=f"autoint {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"autoint_cli.cli.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except UserError as e:
        print(f"autoint: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("autoint: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
