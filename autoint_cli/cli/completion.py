"""``autoint completion bash|zsh|tcsh``: print a shell completion script for autoint.

The script is generated from the same argparse parser the commands run with (by `shtab`,
statically: no Python runs when the shell completes), so subcommands, flags and choices stay
in step with the installed version. Install it once, e.g. for bash::

    autoint completion bash > ~/.local/share/bash-completion/completions/autoint

shtab is an optional dependency (``pip install shtab``): only this command needs it.
"""

from __future__ import annotations

from ..errors import UserError
from .main import build_parser

SHELLS = ("bash", "zsh", "tcsh")


def register(sub) -> None:
    p = sub.add_parser(
        "completion",
        help="print a shell completion script (bash, zsh, tcsh)",
        description="Print a completion script for autoint's subcommands, flags and choices "
        "to stdout. bash: autoint completion bash > "
        "~/.local/share/bash-completion/completions/autoint; zsh: autoint completion zsh > "
        '"${fpath[1]}/_autoint". Needs the shtab package (pip install shtab).',
    )
    p.add_argument("shell", choices=SHELLS, help="the shell to complete in")
    p.set_defaults(func=run)


def run(args) -> int:
    try:
        import shtab
    except ImportError:
        raise UserError("completion: needs the shtab package: pip install shtab") from None

    print(shtab.complete(build_parser(), shell=args.shell), end="")
    return 0
