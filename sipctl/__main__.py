"""``python -m sipctl``: the command line (:mod:`sipctl.cli`)."""

import sys

from sipctl.cli import main

sys.exit(main())
