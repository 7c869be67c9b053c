"""Numeric guards in flight: a diverging law hands the vehicle to PID, and the service says so.

In process, on the service's own control tick (`FlightService._tick`, the supervisor's one
switch path): the take-over told to every peer (PARAM_VALUE, STATUSTEXT, run.json) and a
PARAM_SET back; gains the law refuses (each in its declared range) reported, the law flying on.
The supervisor's own unit tests are in tests/fcservice/service/test_supervisor.py.
With real processes (a lockstep `fcplant`, `fcservice run`, mosquitto): SOSMC with its thesis
preset, unstable in the cascade on this plant (README), is caught in flight; the STATUSTEXT
reaches a ground station on the plant's GCS port, FC_CTRL reads PID there, the MQTT status
carries the event, run.json records it and PID brings the vehicle back to its reference.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections import defaultdict
from dataclasses import replace

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from fcservice.control.divergence import GuardLimits, bounds_for
from fcservice.control.laws import law_id
from fcservice.control.types import Reference, VehicleState
from fcservice.control.vehicle import NominalVehicle
from fcservice.flightlog import read_flight_log
from fcservice.guidance import phases
from fcservice.service.app import FlightService
from fcservice.service.supervisor import Supervisor
from fcservice.service.vehicle.px4 import PX4
from fcservice.service.options import ServiceOptions
from fcservice.service.param_server import decode_int32, encode_int32, handle_param_message
from fcservice.service.params import ParamStore, guard_limits
from plant.frames import euler_to_quat
from plant.link import MavlinkLink, free_local_port

from ..fcservice.service.conftest import TRUE_STATE, plant_factory, run_folder_of, run_summary, start_service  # noqa: F401
from ..fcservice.service.test_e2e_mqtt import _start_broker, _subscribe, _until
from ..fcservice.service.test_e2e_params import Gcs

DT = 1 / 250
BOUND = 5.0  # m: the largest position error after the fallback (docs/robustness.md)
HOVER = VehicleState(position=(0.0, 0.0, 2.0), velocity=np.zeros(3), quaternion=euler_to_quat([0.0, 0.0, 0.0]),
                     body_rates=np.zeros(3))
REFERENCE = Reference(position=(0.0, 0.0, 2.0))


def _service(tmp_path, **options) -> FlightService:
    """A service holding at 2 m with its law running, its sends kept (no vehicle, no socket)."""
    service = FlightService(ServiceOptions(hold=True, **options), tmp_path / "run")
    service.link, service.profile = _Link(), PX4()
    service.supervisor = Supervisor(service.store)
    service.phase = phases.Hold((0.0, 0.0, 2.0), 0.0)
    service.status.state_time = 0.0
    return service


class _Link:
    """What `_tick` needs of a link: a codec and somewhere to send."""

    def __init__(self) -> None:
        self.mav = mavlink.MAVLink(None)
        self.sent: list = []

    def send(self, msg) -> None:
        self.sent.append(msg)


def test_the_guard_parameters_are_the_detector_limits():
    assert guard_limits(ParamStore.defaults()) == GuardLimits()
    assert guard_limits(ParamStore.defaults().with_value("FC_GUARD_EN", 0)) is None
    tighter = ParamStore.defaults().with_values({"FC_GUARD_TILT": 45.0, "FC_GUARD_WIN": 0.0})
    assert guard_limits(tighter).tilt == pytest.approx(math.radians(45.0)) and guard_limits(tighter).window == 0.0


def _param_set(name: str, value: int):
    return mavlink.MAVLink_param_set_message(1, 191, name.encode(), encode_int32(value, "bytewise"),
                                             mavlink.MAV_PARAM_TYPE_INT32)


SPINNING = VehicleState(position=(0.0, 0.0, 2.0), velocity=np.zeros(3), quaternion=euler_to_quat([0.0, 0.0, 0.0]),
                        body_rates=(2 * GuardLimits().body_rate, 0.0, 0.0))


def test_a_guard_take_over_in_the_shell_tells_every_peer_and_run_json(tmp_path):
    # GIVEN the service flying SOSMC, hovering
    service = _service(tmp_path, law="sosmc")
    service._tick(HOVER, 0.0)
    # WHEN the vehicle spins beyond the guard's limit for its window
    window_ticks = round(GuardLimits().window / DT)
    for k in range(1, window_ticks + 2):
        service._tick(SPINNING, k * DT)
    # THEN PID is in command and FC_CTRL says so, with a PARAM_VALUE queued for every peer
    assert service.supervisor.law == "pid" and service.store["FC_CTRL"] == law_id("pid")
    sent = [m for m in service._param_out if m.get_type() == "PARAM_VALUE"]
    assert [m.param_id for m in sent] == ["FC_CTRL"] and decode_int32(sent[0].param_value)[0] == law_id("pid")
    # AND the event says why, as the last event, on STATUSTEXT too
    assert service.events[-1]["event"] == "guard: SOSMC diverged (rate x 24 > 12 rad/s); PID in command"
    assert any(m.get_type() == "STATUSTEXT" and m.text.startswith("guard: SOSMC") for m in service.link.sent)
    # WHEN the ground station sets FC_CTRL back to SOSMC
    service._apply_params(handle_param_message(service.store, _param_set("FC_CTRL", law_id("sosmc")), flying=True))
    service._tick(HOVER, (window_ticks + 2) * DT)
    assert service.supervisor.law == "sosmc" and service.events[-1]["event"] == "law switched to SOSMC"
    # AND run.json keeps the take-over
    service.link = None  # closed, as at the end of a run
    service.files.write(service.summary(), service.store)
    summary = run_summary(service.run_dir)
    assert [f["kind"] for f in summary["guard_fallbacks"]] == ["rate"] and summary["guard_fallbacks"][0]["law"] == "sosmc"
    assert sum(e["event"].startswith("guard:") for e in summary["events"]) == 1


def test_gains_the_law_refuses_are_reported_and_the_law_flies_on(tmp_path):
    # GIVEN FOBC flying; WHEN a ground station sets its order q to 0, inside the declared range
    # but refused by the law (q must lie in (0, 1))
    service = _service(tmp_path, law="fobc")
    write = mavlink.MAVLink_param_set_message(1, 191, b"FOBC_Q_XY", 0.0, mavlink.MAV_PARAM_TYPE_REAL32)
    service._apply_params(handle_param_message(service.store, write, flying=True))
    service._tick(HOVER, 0.0)
    service._tick(HOVER, DT)
    # THEN the control loop goes on with the gains it had, and says why
    setpoints = [m for m in service.link.sent if m.get_type() == "SET_ATTITUDE_TARGET"]
    assert len(setpoints) == 2 and all(math.isfinite(m.thrust) for m in setpoints)
    (warning,) = [m for m in service.link.sent if m.get_type() == "STATUSTEXT" and m.text.startswith("gains not")]
    assert warning.severity == mavlink.MAV_SEVERITY_WARNING
    assert service.supervisor.law == "fobc" and service.supervisor.controller.gains.q[0] == pytest.approx(0.3)
    assert sum(e["event"].startswith("gains not applied, FOBC flies on: ") for e in service.events) == 1


@pytest.mark.e2e
async def test_an_unstable_law_in_flight_falls_back_to_pid_and_the_vehicle_recovers(
        plant_factory, tmp_path):  # noqa: F811
    port = free_local_port("tcp")
    broker = _start_broker(port, tmp_path / "broker.log")
    # on the exact state: SOSMC's thesis preset must fly into scenario time before it diverges
    # (on the PX4-like estimate it diverged during the take-off, and the log held PID alone)
    plant = plant_factory("iv-hover", TRUE_STATE)
    out = tmp_path / "runs"
    service = start_service(plant, out, "--scenario", "iv-hover", "--law", "sosmc", "--preset", "thesis",
                            "--duration", "12", "--mqtt", f"mqtt://127.0.0.1:{port}", "--quiet")
    gcs = Gcs(await MavlinkLink.open(f"udpin:127.0.0.1:{plant.gcs_port}", system=255, component=190))
    heard: dict[str, list] = defaultdict(list)
    stop = asyncio.Event()
    subscriber = asyncio.create_task(_subscribe(port, heard, stop))
    try:
        # THEN a ground station hears why, from the service
        text = await gcs.expect(lambda m: gcs.from_service("STATUSTEXT")(m) and m.text.startswith("guard:"), 180.0)
        assert text.text.startswith("guard: SOSMC diverged (") and text.severity == mavlink.MAV_SEVERITY_CRITICAL
        # AND reads FC_CTRL = PID
        start = len(gcs.heard)
        gcs.send(gcs.link.mav.param_request_read_encode(1, 191, b"FC_CTRL", -1))
        read = await gcs.expect(lambda m: gcs.from_service("PARAM_VALUE")(m) and m.param_id == "FC_CTRL", 10.0, start)
        assert decode_int32(read.param_value)[0] == law_id("pid")
        # AND a dashboard sees the event on MQTT
        await _until(lambda: any(b"guard: SOSMC diverged" in p for p in heard["fcs/1/status"]), 30.0)
        code = await asyncio.to_thread(service.wait, 240)
    finally:
        stop.set()
        subscriber.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await subscriber
        gcs.task.cancel()
        await gcs.link.close()
        if service.poll() is None:
            service.kill()
        broker.kill()
        broker.wait(10)
    assert code == 0, service.stdout.read()
    folder = run_folder_of(out)
    summary = run_summary(folder)
    assert summary["result"] == "landed" and summary["law"] == "pid"
    (fallback,) = summary["guard_fallbacks"]
    assert fallback["law"] == "sosmc" and fallback["fallback"] == "pid"

    # AND PID flew from the tick of the verdict on, the law changing once
    log = read_flight_log(folder / "flight.tlog")
    assert log.meta["laws"] == ["sosmc", "pid"]
    k = int(np.flatnonzero(log.law == law_id("pid"))[0])
    assert np.all(log.law[:k] == law_id("sosmc")) and np.all(log.law[k:] == law_id("pid"))
    # the verdict came one window after the divergence began: the position error, or the U
    # wanted against the vehicle's authority, past its limit on every tick of the window
    limits = GuardLimits()
    error = np.linalg.norm(log.y[:, :3] - log.y_ref[:, :3], axis=1)
    if fallback["kind"] == "command":
        authority = bounds_for(NominalVehicle(), None).authority
        outside, window = np.nanmax(np.abs(log.u) / authority, axis=1) > limits.command_factor, limits.window
    else:
        assert fallback["kind"] == "position", fallback
        outside, window = error > limits.position_error, limits.position_window
    onset = k - int(np.argmin(outside[:k][::-1]))  # the first tick of the run of outside ticks before k
    assert outside[k - 1] and log.t[k] - log.t[onset] == pytest.approx(window, abs=2.5 * DT)
    # AND the vehicle recovers: never further than BOUND from its reference after the fallback,
    # and back within 0.3 m of it for the last second
    assert error[k:].max() < BOUND
    assert error[-round(1.0 / DT):].max() < 0.3
