"""The mission's wait for the vehicle's first state, bounded by the profile (ArduPilot's
LOCAL_POSITION_NED needs its EKF's origin): progress lines, then the reason. A stand-in for the
shell holds only what that one step reads."""

from __future__ import annotations

import asyncio
from types import SimpleNamespace

import pytest
from pymavlink.dialects.v20 import common as mavlink

from fcservice.service.mission import FlightAborted, Mission
from fcservice.service.vehicle.profile import profile_for


def _shell(ready_timeout: float) -> SimpleNamespace:
    profile = profile_for(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)
    profile.ready_timeout = ready_timeout  # type: ignore[misc]
    said: list[str] = []
    return SimpleNamespace(profile=profile, status=SimpleNamespace(state=None), said=said,
                           event=lambda text, *a, **k: said.append(text), check_link=lambda: None)


def test_a_vehicle_that_never_becomes_ready_ends_the_flight_with_the_reason_after_progress_lines():
    shell = _shell(ready_timeout=1.6)
    with pytest.raises(FlightAborted, match="never became ready: no LOCAL_POSITION_NED .*EKF.* within 1.6 s"):
        asyncio.run(Mission(shell)._wait_for_state())  # type: ignore[arg-type]
    assert shell.said and all(line.startswith("waiting for LOCAL_POSITION_NED") for line in shell.said)


def test_the_wait_ends_when_the_first_state_comes():
    shell = _shell(ready_timeout=30.0)

    async def state_after_a_while() -> None:
        waiting = asyncio.create_task(Mission(shell)._wait_for_state())  # type: ignore[arg-type]
        await asyncio.sleep(0.2)
        shell.status.state = object()
        await asyncio.wait_for(waiting, 5.0)

    asyncio.run(state_after_a_while())
