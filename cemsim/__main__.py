"""``python -m cemsim ...``: the same command line as ``cemsim``."""

import sys

from cemsim.cli import main

sys.exit(main())
