"""Thin command-line entry points: each module wires a library function to flags."""


def add_set_argument(parser, example: str) -> None:
    """The repeatable ``--set KEY=VALUE`` config override (``args.overrides``)."""
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=f"{example} (repeatable; default: none)",
    )


def int_in(lo: int, hi: int | None = None):
    """An argparse ``type`` for a whole number in ``lo..hi`` (``hi`` None: no upper end); a bad
    value is argparse's one-line error naming the flag."""
    import argparse

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if value < lo or (hi is not None and value > hi):
            where = f"≥ {lo}" if hi is None else f"in {lo}..{hi}"
            raise argparse.ArgumentTypeError(f"{value} must be {where}")
        return value

    parse.__name__ = "int"
    return parse
