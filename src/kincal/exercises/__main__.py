"""``python -m kincal.exercises check FILE`` — the same as ``kincal exercises check FILE``."""

import sys

from kincal.cli import main

sys.exit(main(["exercises", *sys.argv[1:]]))
