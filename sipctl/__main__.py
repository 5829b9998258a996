"""``python -m sipctl``: the command line (:mod:`sipctl.cli`)."""

import sys

from sipctl.cli.commands import entry

sys.exit(entry())
