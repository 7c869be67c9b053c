"""Where a real autopilot's SITL is: the ``run`` script an environment variable names, or a
skip that says how to set it (tests against a real SITL run only where it is)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

__all__ = ["sitl_run_script"]

EXAMPLES = {"FCS_PX4_SITL": "../shared/px4-sitl/run", "FCS_ARDUPILOT_SITL": "../shared/ardupilot-sitl/run"}


def sitl_run_script(variable: str) -> Path:
    """The executable ``run`` script ``$variable`` names; the calling test skips, with the reason, otherwise."""
    run = os.environ.get(variable)
    if not run:
        pytest.skip(f"{variable} is not set (the path of a SITL run script, e.g. {EXAMPLES.get(variable, 'run')})")
    if not os.access(run, os.X_OK):
        pytest.skip(f"{variable}={run} is not an executable run script")
    return Path(run)
