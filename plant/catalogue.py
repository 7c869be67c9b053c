"""The names the plant offers, without its physics: the dynamics models, the rigs and the
scenario catalogue. Light on purpose (no numpy, no numba): `fcplant --help` and the
parameter tables read them before any kernel is imported."""

from __future__ import annotations

from pathlib import Path

__all__ = [
    "AUTOPILOTS",
    "CATALOGUE",
    "DEFAULT_FIDELITY",
    "ESTIMATORS",
    "EXTENSIONS",
    "FIDELITIES",
    "MODELS",
    "RIGS",
    "TORQUE_EXTENSION",
    "scenario_names",
]

MODELS = ("newton-euler", "thesis")  # the keys of `plant.dynamics.MODELS`
RIGS = ("free", "gimbal")
AUTOPILOTS = ("px4", "ardupilot")  # the dialects fcplant speaks (`plant.autopilot.fidelity.ARDUCOPTER`)
FIDELITIES = ("ideal", "px4")  # the keys of `plant.autopilot.fidelity.FIDELITIES`
DEFAULT_FIDELITY = "ideal"  # "px4" once the service lands and disarms by PX4's rules
TORQUE_EXTENSION = "torque"  # not PX4: torque setpoints and MAV_CMD_USER_1 (scenario time 0)
EXTENSIONS = (TORQUE_EXTENSION,)
ESTIMATORS = ("model", "truth")  # what ODOMETRY reports: `plant.estimator`'s model, or the exact state
CATALOGUE = Path(__file__).with_name("scenarios")


def scenario_names() -> list[str]:
    """The catalogue, sorted; a name's index here is its FC_SCENARIO / SIM_SCENARIO value."""
    return sorted(path.stem for path in CATALOGUE.glob("*.toml"))
