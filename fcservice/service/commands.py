"""Asking the vehicle: COMMAND_LONG matched to its COMMAND_ACK by a future, and waits on the
vehicle's time, each bounded by a wall-clock time-out and broken by a link loss."""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from fcservice.service.outcome import FlightAborted
from fcservice.service.vehicle.status import VehicleStatus

__all__ = ["Commander", "OUR_IDS"]

OUR_IDS = (1, 191)  # the service's system and component (MAV_COMP_ID_ONBOARD_COMPUTER)
# The first try waits 1 s and each retry twice as long as the one before (1 + 2 + 4 s): a vehicle
# starved of CPU (a lockstep fcplant or a SITL on a loaded machine) answered SET_MESSAGE_INTERVAL
# and SET_MODE after more than the 3 s that three 1 s tries gave it, and the flight was aborted.
_COMMAND_TIMEOUT = 1.0
_COMMAND_RETRIES = 3
_MAV_RESULTS = frozenset(mavlink.enums["MAV_RESULT"])


class Commander:
    """Commands to the vehicle and waits on it; `check_link` raises VehicleLost after a loss."""

    def __init__(self, status: VehicleStatus, check_link: Callable[[], None]) -> None:
        self.status = status
        self.check_link = check_link
        self.link: Any = None
        self.acks: dict[int, asyncio.Future[int]] = {}
        self._answered: dict[int, int] = {}  # command → its last result (a repeated ack is no stray)

    def on_ack(self, msg: Any) -> bool:
        """Take a COMMAND_ACK from the vehicle; False when it answers no command of ours."""
        future = self.acks.get(msg.command)
        ours = (
            msg.result in _MAV_RESULTS
            and msg.target_system in (0, OUR_IDS[0])
            and msg.target_component in (0, OUR_IDS[1])
        )
        if ours and future is not None and not future.done():
            future.set_result(msg.result)
            self._answered[msg.command] = msg.result
            return True
        # the same answer again is no stray: PX4 acknowledges a mode command twice
        return ours and future is None and self._answered.get(msg.command) == msg.result

    async def command(self, command: int, *params: float, retries: int = _COMMAND_RETRIES) -> int:
        """COMMAND_LONG to the vehicle; the MAV_RESULT, or FlightAborted when never acknowledged."""
        assert self.link is not None
        padded = [*map(float, params), *([0.0] * (7 - len(params)))]
        for attempt in range(retries):
            future: asyncio.Future[int] = asyncio.get_running_loop().create_future()
            self.acks[command] = future
            self.link.send(self.link.mav.command_long_encode(*self.status.target, command, attempt, *padded))
            try:
                async with asyncio.timeout(_COMMAND_TIMEOUT * 2**attempt):
                    result = await future
            except TimeoutError:
                self.check_link()
                continue
            finally:
                self.acks.pop(command, None)
            if result == mavlink.MAV_RESULT_IN_PROGRESS:
                continue
            return result
        raise FlightAborted(f"command {command} never acknowledged")

    async def command_ok(self, what: str, command: int, *params: float) -> None:
        result = await self.command(command, *params)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            raise FlightAborted(f"{what} refused by the vehicle (MAV_RESULT {result})")

    async def until(self, condition: Callable[[], bool], timeout: float | None) -> None:
        """Wait (wall clock ≤ timeout; None: no limit) until condition() holds; VehicleLost
        when the link goes meanwhile."""
        async with asyncio.timeout(timeout):
            while not condition():
                self.check_link()
                await asyncio.sleep(0.005)
        self.check_link()

    async def sim_wait(self, seconds: float, timeout: float) -> None:
        """Wait `seconds` of vehicle time (fast in lockstep), at most `timeout` wall seconds."""
        start = self.status.state_time
        await self.until(lambda: self.status.state_time - start >= seconds, timeout)

    async def sim_wait_for(self, condition: Callable[[], bool], seconds: float, timeout: float) -> None:
        """Until condition() holds, within `seconds` of vehicle time (TimeoutError after), at
        most `timeout` wall seconds."""
        start = self.status.state_time
        await self.until(lambda: condition() or self.status.state_time - start >= seconds, timeout)
        if not condition():
            raise TimeoutError(f"not within {seconds:g} s of vehicle time")

    async def vehicle_time_until(self, condition: Callable[[], bool], seconds: float) -> bool:
        """condition() within `seconds` of vehicle time. The wall bound (20× that, at least a
        minute) only catches a vehicle clock that all but stopped: a lockstep vehicle on a
        loaded machine ran at 0.2× real time, measured, and tripped a bound of 4×; a state
        stream that stops is the state-loss watchdog's (`StateLost`)."""
        try:
            await self.sim_wait_for(condition, seconds, timeout=max(60.0, 20 * seconds))
        except TimeoutError:
            return False
        return True
