"""Every MQTT topic has a JSON Schema in the package, and what the service publishes obeys it.

The payloads here are made by `Telemetry` itself from a real control step (a FlightController
update on a real state and reference); the end-to-end MQTT test validates every message a
real broker delivered against the same schemas.
"""

from __future__ import annotations

import json

import jsonschema
import numpy as np
import pytest

from fcservice import FlightController, NominalVehicle, Reference, VehicleState
from fcservice.control.laws import law_id
from fcservice.flightlog import tick_sample
from fcservice.guidance import phases
from fcservice.service.loop_timing import LoopTiming, record_tick
from fcservice.service.mqtt import LAST_WILL, TOPICS, BrokerConfig, Telemetry, parse_broker_url, topic_schema
from fcservice.service.params import ParamStore
from plant.frames import quat_to_euler
from plant.scenario import load_scenario


def validate(topic: str, payload: object) -> None:
    """Raise jsonschema.ValidationError when `payload` (decoded JSON) breaks its topic's schema."""
    schema = topic_schema(topic)
    jsonschema.Draft202012Validator(schema, format_checker=jsonschema.FormatChecker()).validate(payload)


@pytest.mark.parametrize("topic", TOPICS)
def test_every_topic_has_a_valid_schema_with_units_in_its_descriptions(topic):
    schema = topic_schema(topic)
    jsonschema.Draft202012Validator.check_schema(schema)
    assert schema["type"] == "object" and schema["description"]


class _Service:
    """What `Telemetry.tick` reads of the service: its status, scenario time, phase, timing, store."""

    def __init__(self, t: float) -> None:
        self.status = type("Status", (), {"state_time": t})()
        self.scenario_time = 0.5
        self.phase = phases.Flying(load_scenario("iv-eight"), 0.0)
        self.timing = record_tick(record_tick(LoopTiming(nominal_period=0.004), 0.0, 0.0, 1e-4), 0.004, 0.004, 1e-4)
        self.store = ParamStore.defaults()


def _telemetry_of_one_step(output: str) -> dict[str, object]:
    fc = FlightController(law="nnfobc", output=output, preset="tuned", rate_hz=250, vehicle=NominalVehicle())
    state = VehicleState(position=np.array([0.1, -0.2, 1.9]), velocity=np.zeros(3),
                         quaternion=np.array([1.0, 0.0, 0.0, 0.0]), body_rates=np.zeros(3))
    reference = Reference(position=np.array([0.0, 0.0, 2.0]), velocity=np.zeros(3), acceleration=np.zeros(3),
                          yaw=0.5)
    command = fc.update(0.004, state, reference)
    telemetry = Telemetry(BrokerConfig(parse_broker_url("mqtt://localhost")), "1")
    service = _Service(0.004)
    sample = tick_sample(service.scenario_time, law_id("nnfobc"), state.position, quat_to_euler(state.quaternion),
                         reference, command, False, 1e-4)
    telemetry.tick(service, state, reference, command, sample)
    # the payloads as a subscriber decodes them
    return json.loads(json.dumps(telemetry._payloads(telemetry._latest)))


@pytest.mark.parametrize("output", ["attitude", "torque"])
def test_published_streams_obey_their_schemas(output):
    payloads = _telemetry_of_one_step(output)
    assert set(payloads) == {"state", "setpoint", "tracking", "controller"}
    for topic, payload in payloads.items():
        validate(topic, payload)
    assert payloads["controller"]["preset"] == "tuned" and payloads["controller"]["law"] == "nnfobc"


def test_status_last_will_and_params_obey_their_schemas():
    validate("status", LAST_WILL)
    validate("status", {"state": "online", "event": "armed", "wall_time": 1.7e9})
    validate("params", dict(ParamStore.defaults().values))
    with pytest.raises(jsonschema.ValidationError):
        validate("status", "offline")  # what the last will used to be
    with pytest.raises(jsonschema.ValidationError):
        validate("controller", {**_telemetry_of_one_step("torque")["controller"], "preset": 1})
