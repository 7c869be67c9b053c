"""Makes the plant tests' offboard client (tests/plant/autopilot/autopilot_client.py) importable here."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(0, str(Path(__file__).parents[1] / "plant" / "autopilot"))
