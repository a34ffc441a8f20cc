"""Every help text, nested subcommands included, reads as plain text: an argument's default is
said once (in its own words or as the formatter's "(default: …)", never both), and no reST markup
(``literal``, :role:`name`) from a module docstring reaches the terminal."""

from __future__ import annotations

import argparse
import re

from autoint_cli.cli.main import HelpFormatter, build_parser

RST = re.compile(r"``|:[a-z]+:`|^\.\. \w+::", re.MULTILINE)


def parsers(parser=None, name="autoint"):
    parser = parser or build_parser()
    yield name, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub_name, sub in action.choices.items():
                yield from parsers(sub, f"{name} {sub_name}")


def test_every_help_says_each_default_once_and_has_no_rest():
    found = list(parsers())
    assert len(found) > 15 and any(n.startswith("autoint reproduce ") for n, _ in found)
    doubled, markup = [], []
    for name, parser in found:
        for action in parser._actions:
            if not action.help or action.help == argparse.SUPPRESS:
                continue
            shown = HelpFormatter(name)._get_help_string(action)
            if "(default" in action.help and shown != action.help:  # said, then appended
                doubled.append(f"{name} {'/'.join(action.option_strings)}: {shown}")
        text = parser.format_help()
        markup += [f"{name}: {m.group(0)!r}" for m in RST.finditer(text)]
    assert not doubled, doubled
    assert not markup, markup
