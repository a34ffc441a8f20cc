"""``python -m autoint_cli``: the same as the ``autoint`` command."""

import sys

from .cli.main import main

sys.exit(main())
