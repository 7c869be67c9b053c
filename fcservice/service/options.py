"""What `fcservice run` was asked to do, validated, and the parameter store it starts from."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

from fcservice.control.laws import PRESETS, law_id
from fcservice.service.params import ParamStore, load_params
from fcservice.setpoint import OUTPUTS
from plant.scenario import scenario_index, scenario_names

if TYPE_CHECKING:
    from fcservice.service.mqtt import BrokerSecurity

__all__ = [
    "DEFAULT_VEHICLE_URL",
    "DEFAULT_CONNECT_TIMEOUT",
    "BASELINES",
    "ServiceOptions",
    "initial_store",
    "scenario_of",
]

DEFAULT_VEHICLE_URL = "udpin:0.0.0.0:14540"
DEFAULT_CONNECT_TIMEOUT = 60.0  # s to wait for the vehicle's first heartbeat (0: forever)
#: Controllers that fly the reference instead of a thesis law (``--baseline``): "autopilot" is
#: the autopilot's own position controller, streamed position targets (the profile's message).
BASELINES: tuple[str, ...] = ("autopilot",)


@dataclasses.dataclass(frozen=True)
class ServiceOptions:
    """What `fcservice run` was asked to do (validated)."""

    vehicle_url: str = DEFAULT_VEHICLE_URL
    scenario: str | None = None  # None: FC_SCENARIO decides (−1: hold)
    hold: bool = False
    law: str | None = None  # overrides FC_CTRL
    output: str | None = None  # overrides FC_OUTPUT
    preset: str | None = None  # overrides FC_PRESET
    rate_hz: int | None = None  # overrides FC_RATE_HZ
    duration: float | None = None  # scenario seconds to fly (default: the scenario's)
    mqtt_url: str | None = None
    mqtt_security: BrokerSecurity | None = None  # user, password file, TLS files (None: none)
    vehicle_name: str = "1"
    params_file: Path | None = None
    out_dir: Path = Path("runs")
    quiet: bool = False
    signing_key: bytes | None = dataclasses.field(default=None, repr=False)  # MAVLink 2 signing secret
    connect_timeout: float = DEFAULT_CONNECT_TIMEOUT  # s; 0: wait forever
    autopilot: str = "auto"  # the profile: "auto" (HEARTBEAT's autopilot field) or one of PROFILE_NAMES
    set_raw_thrust: bool = False  # the user lets the service set ArduPilot's GUID_OPTIONS raw-thrust bit
    baseline: str | None = None  # one of BASELINES: it flies the reference, no law runs


def initial_store(options: ServiceOptions) -> ParamStore:
    """The parameter file's values (or the defaults) with the command line's overrides."""
    store = load_params(options.params_file) if options.params_file else ParamStore.defaults()
    overrides: dict[str, int] = {}
    if options.preset is not None:
        overrides["FC_PRESET"] = PRESETS.index(options.preset)
    if options.law is not None:
        overrides["FC_CTRL"] = law_id(options.law)
    if options.output is not None:
        overrides["FC_OUTPUT"] = OUTPUTS.index(options.output)
    if options.rate_hz is not None:
        overrides["FC_RATE_HZ"] = int(options.rate_hz)
    if options.scenario in scenario_names():
        overrides["FC_SCENARIO"] = scenario_index(options.scenario)
    elif options.hold or options.scenario is not None:  # --hold, or a scenario file
        overrides["FC_SCENARIO"] = -1
    return store.with_values(overrides)


def scenario_of(options: ServiceOptions, store: ParamStore) -> str | None:
    """The scenario to fly (a catalogue name or a file), None to hold."""
    index = int(store["FC_SCENARIO"])
    return options.scenario or (scenario_names()[index] if index >= 0 else None)
