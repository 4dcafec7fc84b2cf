"""``python -m clearance``: the command-line interface."""

import sys

from clearance.cli import entry

sys.exit(entry())
