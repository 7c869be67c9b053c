"""``python -m plant``: the same as ``fcplant``."""

import sys

from plant.cli import main

sys.exit(main())
