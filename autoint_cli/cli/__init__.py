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
