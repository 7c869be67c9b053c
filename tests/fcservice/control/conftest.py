"""Lets the controller tests import their closed-loop harness, ``flight_harness.py`` beside them
(``--import-mode=importlib`` puts no test directory on sys.path)."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
