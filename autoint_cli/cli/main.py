"""``autoint`` — the command-line entry point.

Each subcommand lives in its own module under ``autoint_cli.cli`` and exposes
``register(subparsers)``, which adds its parser and sets ``func`` to the function to run.
"""

from __future__ import annotations

import argparse
import difflib
import errno
import importlib
import os
import re
import signal
import sys

# `threads` (imported for its effect) puts OMP_WAIT_POLICY in the environment before anything
# imports torch (the subcommand modules do): libgomp reads it once, when it loads.
from .. import __version__, threads  # noqa: F401
from ..errors import UserError
from ..stamps import set_command

# Subcommand modules, in the order ``autoint --help`` lists them.
COMMANDS = [
    "demo",
    "train",
    "configs",
    "render",
    "view",
    "eval",
    "experiment",
    "make_scene",
    "process_data",
    "scene_info",
    "setup_metrics",
    "reproduce",
    "compare",
    "download",
    "completion",
]


class Parser(argparse.ArgumentParser):
    """Command-line mistakes in the one-line ``autoint: error: <message>`` form (exit 2), like
    every other bad input, with the ``--help`` to read; every argument's help shows its default.

    Subcommand parsers are this class too (`add_subparsers` makes them of the parser's class),
    and an unknown flag is reported against the subcommand it was given to."""

    def __init__(self, *args, **kwargs):
        raw = kwargs.get("formatter_class") is argparse.RawDescriptionHelpFormatter
        kwargs["formatter_class"] = RawHelpFormatter if raw else HelpFormatter
        for key in ("description", "epilog"):  # module docstrings: no reST in a terminal
            if kwargs.get(key):
                kwargs[key] = plain_text(kwargs[key])
        super().__init__(*args, **kwargs)

    def error(self, message: str):
        self.exit(2, f"autoint: error: {message} (see {self.prog} --help)\n")

    def parse_args(self, args=None, namespace=None):
        parsed, extras = self.parse_known_args(args, namespace)
        if extras:
            # argparse reports leftovers from the top-level parser: name the subcommand's help
            # and its closest flag instead.
            sub = self._subcommand(getattr(parsed, "command", None)) or self
            hint = ""
            flags = [o for a in sub._actions for o in a.option_strings]
            close = difflib.get_close_matches(extras[0].split("=")[0], flags, n=1)
            if extras[0].startswith("-") and close:
                hint = f"; did you mean {close[0]}?"
            sub.error(f"unrecognized arguments: {' '.join(extras)}{hint}")
        return parsed

    def _subcommand(self, name: str | None) -> argparse.ArgumentParser | None:
        for action in self._actions:
            if isinstance(action, argparse._SubParsersAction) and name in action.choices:
                return action.choices[name]
        return None


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Each argument's help ends with its default, ``(default: …)``, except where there is
    nothing to show (None, False, an empty list: the help says what absence means)."""

    def _get_help_string(self, action):
        nothing = action.default is None or action.default is False or action.default == []
        if nothing or action.default is argparse.SUPPRESS:
            return action.help
        return super()._get_help_string(action)


def plain_text(text: str) -> str:
    """reST markup of a docstring as a terminal shows it: ``x`` and :role:`x` → x."""
    text = re.sub(r":[a-z]+:`~?([^`]+)`", r"\1", text)
    return re.sub(r"``([^`]+)``", r"\1", text)


class RawHelpFormatter(HelpFormatter, argparse.RawDescriptionHelpFormatter):
    """`HelpFormatter` with the description and epilog printed as written (config tables)."""


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="autoint",
        description="Fast neural volume rendering by automatic integration (AutoInt).",
    )
    parser.add_argument("--version", action="version", version=f"autoint {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"autoint_cli.cli.{name}").register(sub)
    return parser


#: Write failures that are the machine's state, not a bug: one line, not a traceback.
WRITE_ERRORS = {errno.ENOSPC, errno.EFBIG, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM}


def _says_errors() -> bool:
    """False on the ranks > 0 of a torchrun launch: every rank meets the same bad input, and
    rank 0 alone reports it (one line, not one per process); the exit status still says."""
    size, rank = (os.environ.get(k, "").strip() for k in ("WORLD_SIZE", "RANK"))
    # a bad WORLD_SIZE or RANK is itself the error to say
    return not (size.isdigit() and rank.isdigit() and 0 < int(rank) < int(size))


def error(text: str) -> None:
    if _says_errors():
        print(f"autoint: error: {text}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    try:  # the parser imports every subcommand (torch too): a Ctrl-C there is a stop as well
        parser = build_parser()
        args = parser.parse_args(argv)
        set_command(["autoint", *(sys.argv[1:] if argv is None else argv)])
        if not getattr(args, "func", None):
            parser.print_help()
            return 0
        if hasattr(signal, "SIGXFSZ"):  # over `ulimit -f`: a failing write (EFBIG), not a kill
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        return int(args.func(args) or 0)
    except UserError as e:
        error(str(e))
        return 2
    except OSError as e:
        if e.errno not in WRITE_ERRORS:
            raise
        error(f"{e.filename or 'write'}: {e.strerror}")
        return 2
    except KeyboardInterrupt as e:
        for s in (signal.SIGINT, signal.SIGTERM):  # exiting: another Ctrl-C must stay quiet
            signal.signal(s, signal.SIG_IGN)
        signum = getattr(e, "signum", None)  # `Interrupted`: stopped and saved on a signal
        if signum is None and _says_errors():
            print("autoint: interrupted", file=sys.stderr)
        return 128 + (signum or signal.SIGINT)  # the shell's code for death by that signal


if __name__ == "__main__":
    sys.exit(main())
