"""`fcservice flights` on the ArduCopter vehicles: who landed, and which flight each is compared with."""

from __future__ import annotations

import math
from pathlib import Path

from fcservice.evaluation.flights import Flight, FlightResult, _service_command, landed_by, with_ratios


def _result(vehicle: str, controller: str, rmse: float) -> FlightResult:
    return FlightResult(
        vehicle, "iv-hover", controller, 0, "landed", "autopilot (LAND)", rmse, rmse, rmse, rmse, rmse, 100.0, 60.0, ""
    )


def test_arducopters_land_mode_is_the_landing_and_its_flights_get_raw_thrust_at_100_hz() -> None:
    # ArduCopter lands and disarms by itself in LAND: the service's landing, not a handed-over one
    landed = {
        "result": "landed",
        "flown": True,
        "events": [
            {"event": "landing: handed to the autopilot's landing mode, which disarms after touchdown"},
            {"event": "vehicle: Disarming motors"},
            {"event": "disarmed by the autopilot 7.7 s after the landing began"},
        ],
    }
    assert landed_by(landed) == "autopilot (LAND)"
    for vehicle in ("ardupilot-sitl", "fcplant-ardupilot"):
        command = _service_command(Flight(vehicle, "iv-hover", "pid"), "udpin:127.0.0.1:1", Path("runs"), None)
        assert command[-3:] == ["--rate", "100", "--set-raw-thrust"]
    assert "--set-raw-thrust" not in _service_command(Flight("px4-sitl", "iv-hover", "pid"), "u", Path("runs"), None)


def test_each_arducopter_flight_is_compared_with_the_same_on_the_other_arducopter() -> None:
    results = with_ratios(
        [
            _result("ardupilot-sitl", "pid", 0.6),
            _result("ardupilot-sitl", "autopilot", 0.3),
            _result("fcplant-ardupilot", "pid", 0.4),
            _result("fcplant-ardupilot", "autopilot", 0.2),
            _result("px4-sitl", "pid", 5.0),
        ]
    )
    by = {(r.vehicle, r.controller): r for r in results}
    assert math.isclose(by["ardupilot-sitl", "pid"].ratio_to_other_vehicle, 1.5)  # its fcplant, not PX4
    assert math.isclose(by["fcplant-ardupilot", "autopilot"].ratio_to_other_vehicle, 2 / 3)
    assert math.isclose(by["ardupilot-sitl", "pid"].ratio_to_baseline, 2.0)
    assert math.isnan(by["px4-sitl", "pid"].ratio_to_other_vehicle)  # no fcplant (PX4) flight here
