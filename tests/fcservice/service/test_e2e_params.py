"""A ground station on the plant's GCS port talks to the service's parameter server mid-flight.

The GCS is a second pymavlink endpoint; the plant forwards between its links as PX4 does.
Bounds at the law switch (NNFOBC → PID, attitude mode, in the figure eight, where the commands
are moving anyway): a jump is a change of the per-tick slope, so the second difference across
the switch must stay below 0.2 N for the thrust U_z and 0.005 rad for φ_d, θ_d (a switch
without bumpless transfer moves U_z by several newtons in one tick).
"""

from __future__ import annotations

import asyncio

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from fcservice.control.laws import law_id
from fcservice.flightlog import read_flight_log
from fcservice.service.param_server import decode_int32, encode_int32
from fcservice.service.params import PARAMETERS
from plant.link import MavlinkLink, read_tlog

from .conftest import TORQUE, TRUE_STATE, run_folder_of, run_summary, start_service

pytestmark = pytest.mark.e2e
INT32 = mavlink.MAV_PARAM_TYPE_INT32
SWITCH_AT = 10.5  # s of scenario time: in the eight


class Gcs:
    """Collects everything the GCS link hears; waits for what a test expects."""

    def __init__(self, link: MavlinkLink) -> None:
        self.link = link
        self.heard: list = []
        self._new = asyncio.Event()
        self.task = asyncio.create_task(self._collect(), name="gcs-rx")

    async def _collect(self) -> None:
        async for rx in self.link.messages():
            self.heard.append(rx.msg)
            self._new.set()

    async def expect(self, predicate, timeout: float, start: int | None = None):
        index = len(self.heard) if start is None else start
        async with asyncio.timeout(timeout):
            while True:
                while index < len(self.heard):
                    msg = self.heard[index]
                    index += 1
                    if predicate(msg):
                        return msg
                self._new.clear()
                await self._new.wait()

    def from_service(self, kind: str):
        return lambda m: m.get_type() == kind and m.get_srcComponent() == 191

    def send(self, msg) -> None:
        self.link.send(msg)


async def _list_all(gcs: Gcs) -> dict[str, object]:
    start = len(gcs.heard)
    gcs.send(gcs.link.mav.param_request_list_encode(1, 191))
    values: dict[int, object] = {}
    count = None
    for _ in range(5):  # then ask for what is missing, as QGroundControl does
        try:
            async with asyncio.timeout(5.0):
                while count is None or len(values) < count:
                    msg = await gcs.expect(gcs.from_service("PARAM_VALUE"), 5.0, start)
                    start = gcs.heard.index(msg) + 1
                    values[msg.param_index] = msg
                    count = msg.param_count
        except TimeoutError:
            pass
        if count is not None and len(values) == count:
            break
        for index in set(range(count or 0)) - set(values):
            gcs.send(gcs.link.mav.param_request_read_encode(1, 191, b"", index))
    return {m.param_id: m for m in values.values()}


async def _refused(gcs: Gcs, name: bytes, value: float, ptype: int, error: int) -> None:
    start = len(gcs.heard)
    gcs.send(gcs.link.mav.param_set_encode(1, 191, name, value, ptype))
    err = await gcs.expect(gcs.from_service("PARAM_ERROR"), 10.0, start)
    text = await gcs.expect(lambda m: gcs.from_service("STATUSTEXT")(m) and "param" in m.text, 10.0, start)
    assert err.param_id == name.decode() and err.error == error, text.text


async def test_gcs_lists_reads_refuses_and_switches_law_mid_flight(plant_factory, tmp_path):
    # the scenario start (MAV_CMD_USER_1) is the torque extension's; the exact state, because the
    # no-jump bound is about the switch, and the estimate's noise alone moved thrust's second
    # difference to 0.34 N in CI
    plant = plant_factory("iv-eight", (*TORQUE, *TRUE_STATE))
    out = tmp_path / "runs"
    service = start_service(plant, out, "--scenario", "iv-eight", "--law", "nnfobc", "--duration", "12", "--quiet")
    gcs = Gcs(await MavlinkLink.open(f"udpin:127.0.0.1:{plant.gcs_port}", system=255, component=190))
    try:
        # GIVEN the service flying the scenario (seen through the plant's forwarding)
        await gcs.expect(lambda m: m.get_type() == "STATUSTEXT" and "time 0" in m.text, 180.0)
        odometry = await gcs.expect(lambda m: m.get_type() == "ODOMETRY", 10.0)
        t0 = odometry.time_usec * 1e-6

        # WHEN the ground station lists every parameter
        listed = await _list_all(gcs)
        # THEN it gets all of them, FC_CTRL with the law flown
        assert sorted(listed) == sorted(p.name for p in PARAMETERS)
        assert decode_int32(listed["FC_CTRL"].param_value)[0] == law_id("nnfobc")
        start = len(gcs.heard)
        gcs.send(gcs.link.mav.param_request_read_encode(1, 191, b"FC_CTRL", -1))
        read = await gcs.expect(gcs.from_service("PARAM_VALUE"), 10.0, start)
        assert read.param_id == "FC_CTRL" and decode_int32(read.param_value)[0] == law_id("nnfobc")

        # AND out-of-range, wrong-type and unknown writes are refused
        await _refused(gcs, b"FC_CTRL", 99.0, INT32, mavlink.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE)
        await _refused(gcs, b"FC_CTRL", 2.5, mavlink.MAV_PARAM_TYPE_REAL32,
                       mavlink.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE)
        await _refused(gcs, b"FC_NO_SUCH", 1.0, mavlink.MAV_PARAM_TYPE_REAL32,
                       mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST)

        # WHEN, in the eight, it sets FC_CTRL to PID (C-cast, as MAVProxy sends it)
        await gcs.expect(lambda m: m.get_type() == "ODOMETRY" and m.time_usec * 1e-6 - t0 >= SWITCH_AT, 180.0)
        start = len(gcs.heard)
        gcs.send(gcs.link.mav.param_set_encode(1, 191, b"FC_CTRL", encode_int32(law_id("pid"), "ccast"), INT32))
        value = await gcs.expect(gcs.from_service("PARAM_VALUE"), 10.0, start)
        assert value.param_id == "FC_CTRL" and decode_int32(value.param_value) == (law_id("pid"), "ccast")
        code = await asyncio.to_thread(service.wait, 240)
    finally:
        gcs.task.cancel()
        await gcs.link.close()
        if service.poll() is None:
            service.kill()
    assert code == 0, service.stdout.read()
    folder = run_folder_of(out)
    assert run_summary(folder)["result"] == "landed"

    # THEN nothing refused changed anything: the log holds exactly NNFOBC, then PID
    log = read_flight_log(folder / "flight.tlog")
    assert log.meta["laws"] == ["nnfobc", "pid"]
    k = int(np.flatnonzero(log.law == law_id("pid"))[0])
    assert log.t[k] >= SWITCH_AT
    # AND the law changed within one control period of the PARAM_SET reaching the service
    old_ticks_after_set = 0
    seen_set = False
    for _, msg in read_tlog(folder / "flight.tlog"):
        if msg.get_type() == "PARAM_SET" and msg.param_id == "FC_CTRL" and msg.param_type == INT32 \
                and msg.param_value == law_id("pid"):
            seen_set = True
        elif seen_set and msg.get_type() == "DEBUG_FLOAT_ARRAY" and msg.array_id == law_id("nnfobc"):
            old_ticks_after_set += 1
    assert seen_set and old_ticks_after_set <= 1
    # AND the commands have no jump at the switch
    window = slice(k - 2, k + 2)
    assert np.abs(np.diff(log.u[window, 2], n=2)).max() < 0.2
    assert np.abs(np.diff(log.y_ref[window, 3:5], n=2, axis=0)).max() < 0.005
