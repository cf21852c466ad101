"""``python -m dctsim``: the command line (the same as the ``dctsim`` script)."""

import sys

from dctsim.scenarios.cli import main

sys.exit(main())
