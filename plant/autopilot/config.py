"""How the plant runs (:class:`PlantConfig`, the CLI's options) and what it counts (:class:`PlantStats`).

Also the constants of its MAVLink identity: system and component ids, the SITL-like default
link URLs and the default telemetry streams per link.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from plant import estimator as estimation
from plant.autopilot import params as plant_params
from plant.autopilot.fidelity import DEFAULT_FIDELITY, EXTENSIONS, FIDELITIES, Fidelity, fidelity_of
from plant.catalogue import AUTOPILOTS
from plant.scenario import scenario_names

__all__ = [
    "API_DEFAULT",
    "COMPONENT_ID",
    "GCS_DEFAULT",
    "PlantConfig",
    "PlantStats",
    "SYSTEM_ID",
    "default_rates",
    "initial_values",
]

SYSTEM_ID = 1
COMPONENT_ID = 1
API_DEFAULT = "udpout:127.0.0.1:14540?bind=0.0.0.0:14580"
GCS_DEFAULT = "udpout:127.0.0.1:14550?bind=0.0.0.0:18570"

# Default streams [Hz] per link, PX4-like: the API link ("onboard") fast, the GCS link slower.
_API_RATES = {
    mavlink.MAVLINK_MSG_ID_ODOMETRY: 50.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 50.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: 10.0,
    mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: 10.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
}
_GCS_RATES = {
    mavlink.MAVLINK_MSG_ID_ODOMETRY: 10.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 20.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: 5.0,
    mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: 2.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
}


def default_rates(fidelity: Fidelity, link: str) -> dict[int, float]:
    """The streams [Hz] a link sends from boot: PX4's per link ("api", "gcs"), none on ArduCopter."""
    if fidelity.ardupilot:
        return {}
    return dict(_API_RATES if link == "api" else _GCS_RATES)


@dataclass(frozen=True)
class PlantConfig:
    """How to run the plant (the CLI's options)."""

    api: str | None = API_DEFAULT
    gcs: str | None = GCS_DEFAULT
    lockstep: bool = False
    rate_hz: float = 250.0  # control period = 1 / rate_hz
    lockstep_wait_s: float = 0.2  # wall time without a setpoint before real time takes over
    scenario: str | None = None  # catalogue name or a .toml path
    model: str = "newton-euler"
    rig: str | None = None  # default: the scenario's rig, else free
    dt: float = 1e-3
    disturbances: bool = True
    tlog: str | None = None
    signing_key: bytes | None = None  # MAVLink 2 signing on both links (plant.link.load_signing_key)
    api_rx_limit_hz: float | None = 20_000.0  # frames/s per peer; above a lockstep service's pace
    gcs_rx_limit_hz: float | None = 1_000.0  # frames/s per peer; a ground station sends far less
    fidelity: str = DEFAULT_FIDELITY  # "px4": as measured on PX4 SITL; "ideal" (plant.autopilot.fidelity)
    extensions: tuple[str, ...] = ()  # non-PX4 extensions at px4 fidelity ("torque")
    estimator: str | None = None  # "model" or "truth"; None: model at px4 fidelity, else truth
    estimator_seed: int = 0
    autopilot: str = "px4"  # the dialect: "px4" (at `fidelity`) or "ardupilot" (ArduCopter)
    attitude_bandwidth: float | None = None  # [rad/s] roll/pitch (AttitudeLoopGains.with_bandwidth); None: MC_*

    def __post_init__(self) -> None:
        if self.autopilot not in AUTOPILOTS:
            raise ValueError(f"autopilot {self.autopilot!r} is not one of {', '.join(AUTOPILOTS)}")
        if self.autopilot == "ardupilot" and self.extensions:
            raise ValueError("extensions are PX4-dialect additions; ArduCopter has none")
        if self.fidelity not in FIDELITIES:
            raise ValueError(f"fidelity {self.fidelity!r} is not one of {', '.join(FIDELITIES)}")
        unknown = [name for name in self.extensions if name not in EXTENSIONS]
        if unknown:
            raise ValueError(f"extension {unknown[0]!r} is not one of {', '.join(EXTENSIONS)}")
        if self.estimator is not None and self.estimator not in estimation.ESTIMATORS:
            raise ValueError(f"estimator {self.estimator!r} is not one of {', '.join(estimation.ESTIMATORS)}")
        bandwidth = self.attitude_bandwidth
        if bandwidth is not None and not (math.isfinite(bandwidth) and bandwidth > 0.0):
            raise ValueError(f"attitude bandwidth must be a positive number of rad/s, got {bandwidth:g}")

    @property
    def estimator_kind(self) -> str:
        return self.estimator or ("model" if fidelity_of(self.autopilot, self.fidelity).estimator_timing else "truth")


@dataclass(frozen=True)
class PlantStats:
    """What the plant counted, for tests and the console."""

    rejected_setpoints: int
    accepted_setpoints: int
    stale_setpoints: int  # lockstep: valid, but answering an older state, so not a clock tick
    forwarded: int
    last_rejection: str
    internal_errors: int = 0  # frames whose handling raised (a bug): reported, never fatal
    ignored_setpoints: int = 0  # torque setpoints without the torque extension: dropped, as PX4 does


def initial_values(config: PlantConfig) -> dict[str, float]:
    """The parameters at boot: the defaults with the configuration's choices."""
    values = plant_params.default_values()
    names = scenario_names()
    if config.scenario is not None and config.scenario in names:
        values["SIM_SCENARIO"] = names.index(config.scenario)
    values["SIM_MODEL"] = plant_params.MODELS.index(config.model)
    if config.rig is not None:
        values["SIM_RIG"] = plant_params.RIGS.index(config.rig)
    values["SIM_DT"] = config.dt
    values["SIM_DIST_EN"] = int(config.disturbances)
    return values
