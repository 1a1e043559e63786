"""``python -m kincal`` runs the command line."""

import sys

from kincal.cli import main

sys.exit(main())
