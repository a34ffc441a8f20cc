"""``python -m autoint_cli``: the same as the ``autoint`` command."""

import sys

from .cli.main import main

if __name__ == "__main__":  # not when a tool merely imports every module
    sys.exit(main())
