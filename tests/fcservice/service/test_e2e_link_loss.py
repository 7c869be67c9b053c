"""Killing and restarting the plant mid-flight: the service reports the loss, stops its
output, reconnects and flies again from a fresh setpoint stream."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from plant.autopilot.params import default_values as autopilot_defaults
from plant.link import read_tlog

from .conftest import run_folder_of, run_summary, start_service

pytestmark = pytest.mark.e2e


def _reader(stream, lines: list[str]) -> threading.Thread:
    thread = threading.Thread(target=lambda: lines.extend(iter(stream.readline, "")), daemon=True)
    thread.start()
    return thread


def _wait_for(lines: list[str], text: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while not any(text in line for line in lines):
        assert time.monotonic() < deadline, f"no {text!r} in:\n{''.join(lines)}"
        time.sleep(0.05)


def test_plant_killed_and_restarted_mid_flight(plant_factory, tmp_path):
    plant = plant_factory("iv-hover")
    out = tmp_path / "runs"
    service = start_service(plant, out, "--scenario", "iv-hover", "--law", "nnfobc", "--duration", "3")
    lines: list[str] = []
    reader = _reader(service.stdout, lines)
    try:
        # GIVEN the service flying the scenario
        _wait_for(lines, "t = 0", 180.0)
        # WHEN the vehicle disappears
        plant.kill()
        # THEN the loss is reported
        _wait_for(lines, "vehicle link lost", 30.0)
        # WHEN it comes back (a new process, on the ground, same ports)
        plant.start()
        _wait_for(lines, "vehicle link back", 30.0)
        # THEN the service flies the scenario again and lands
        code = service.wait(240)
    finally:
        if service.poll() is None:
            service.kill()
    reader.join(5)
    assert code == 0, "".join(lines)
    folder = run_folder_of(out)
    summary = run_summary(folder)
    assert summary["result"] == "landed"
    events = {e["event"]: e["wall_time"] for e in summary["events"]}
    lost = next(t for e, t in events.items() if e.startswith("vehicle link lost"))
    back = next(t for e, t in events.items() if e.startswith("vehicle link back"))
    offboard_requests = [e for e in summary["events"] if e["event"] == "offboard (confirmed by the heartbeat)"]
    assert len(offboard_requests) == 2 and offboard_requests[1]["wall_time"] > back
    # AND no setpoint went out while the vehicle was gone
    sent_while_lost = [
        stamp for stamp, msg in read_tlog(folder / "flight.tlog")
        if msg.get_type() in ("SET_ATTITUDE_TARGET", "SET_ACTUATOR_CONTROL_TARGET") and lost + 0.1 < stamp < back
    ]
    assert sent_while_lost == []
    # AND before OFFBOARD was requested again, a second of fresh setpoints went out as a live
    # stream. A second of vehicle time, read from the setpoints' stamps (the state each answers),
    # not 250 setpoints: on a loaded machine the lockstep plant falls back to real time while the
    # service waits for a core, and the service then answers only the freshest state (245 seen).
    # The second counts from the state at which the stream was enabled, one answered state
    # before the first setpoint: so the span plus one gap between answered states.
    answered = np.array([msg.time_boot_ms / 1e3 for stamp, msg in read_tlog(folder / "flight.tlog")
                         if msg.get_type() == "SET_ATTITUDE_TARGET"
                         and back < stamp < offboard_requests[1]["wall_time"]])
    gaps = np.diff(answered)
    assert answered[-1] - answered[0] + gaps.max() >= 1.0
    assert gaps.max() < autopilot_defaults()["COM_OF_LOSS_T"]  # no gap the autopilot calls a loss
