"""The landing: the last phase of the mission, from the scenario's end (or a stop) to disarmed.

The service's own landing (PX4's rules, `LandingRules`): descend below the ground; when the
vehicle has stopped descending (or says it is landed: `mission_rules.Touchdown`) cut the thrust
to its minimum; wait for the autopilot to report landed; disarm, asking again while it refuses.
Should it never report landed, or keep refusing, the landing is handed to the autopilot
(NAV_LAND), the service waits for it to disarm and the flight ends non-zero with the reason: the
vehicle is safe, the sequence failed. An autopilot that lands by itself
(`LandingRules.by_autopilot`: ArduCopter's LAND mode) is given the landing at once, and the
flight ends when it has disarmed. Stopped mid-flight, `leave_safely` asks the autopilot to land.
"""

from __future__ import annotations

import contextlib
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

from fcservice.guidance import phases
from fcservice.service.mission_rules import Touchdown
from fcservice.service.outcome import FlightAborted, VehicleLost
from fcservice.service.vehicle.profile import LandingRules

if TYPE_CHECKING:
    from fcservice.service.app import FlightService
    from fcservice.service.mission import Mission

__all__ = ["Landing"]


class Landing:
    """The landing of the flight `mission` flies on its shell."""

    def __init__(self, mission: Mission) -> None:
        self.mission = mission

    @property
    def service(self) -> FlightService:
        return self.mission.service

    async def land(self) -> None:
        """Land and disarm (module docstring); FlightAborted with the reason when the sequence fails."""
        service, status, profile = self.service, self.service.status, self.mission.profile
        rules = profile.landing
        if rules.by_autopilot:
            await self._autopilot_lands(rules)
            return
        service.event("landing")
        service.phase = phases.Descend(tuple(self.mission.position()), self.mission.yaw(), status.state_time)
        touchdown = Touchdown(rules.touchdown_hold)

        def touched_down() -> bool:
            state = status.state
            return touchdown.update(
                status.state_time,
                profile.landed(status.landed_state),
                phases.phase_reference(service.phase, status.state_time),
                None if state is None else float(state.velocity[2]),
            )

        await service.until(touched_down, timeout=120.0)
        service.phase = phases.Idle(self.mission.yaw())  # minimum thrust: the land detector's condition
        service.supervisor = None
        service.event("touchdown: thrust at its minimum until the vehicle reports landed")
        landed = await service.vehicle_time_until(
            lambda: profile.landed(status.landed_state) is not False, rules.landed_timeout
        )
        if landed and await self._disarm(rules):
            service.output_enabled = False
            service.event("disarmed")
            service.finish("landed")
            return
        why = (
            f"the vehicle did not report landed within {rules.landed_timeout:g} s"
            if not landed
            else f"disarming refused {rules.disarm_attempts} times"
        )
        await self._hand_over_landing(why, rules.handover_timeout)

    async def _autopilot_lands(self, rules: LandingRules) -> None:
        """The autopilot's own landing (ArduCopter's LAND mode): its land detector and its
        auto-disarm end the flight; bounded by `handover_timeout` of vehicle time."""
        service, status = self.service, self.service.status
        command, params = self.mission.profile.land_command()
        service.event("landing: handed to the autopilot's landing mode, which disarms after touchdown")
        service.offboard_held = False  # the mode change is ours: not the vehicle leaving offboard by itself
        await service.command_ok("landing mode", command, *params)
        service.output_enabled = False
        service.supervisor = None
        since = status.state_time
        if await service.vehicle_time_until(lambda: not status.armed, rules.handover_timeout):
            service.event(f"disarmed by the autopilot {status.state_time - since:.1f} s after the landing began")
            service.finish("landed")
            return
        raise FlightAborted(f"the autopilot's landing did not disarm within {rules.handover_timeout:g} s")

    async def _disarm(self, rules: LandingRules) -> bool:
        """Disarm, asking again every `disarm_retry` s while the vehicle refuses (bounded)."""
        service = self.service
        for attempt in range(1, rules.disarm_attempts + 1):
            result = await service.command(
                mavlink.MAV_CMD_COMPONENT_ARM_DISARM, *self.mission.profile.disarm_params(forced=False)
            )
            if result == mavlink.MAV_RESULT_ACCEPTED:
                return True
            if attempt == 1 or attempt == rules.disarm_attempts:
                service.event(
                    f"disarming refused (MAV_RESULT {result}); asking again ({attempt}/{rules.disarm_attempts})"
                )
            with contextlib.suppress(TimeoutError):
                await service.sim_wait(rules.disarm_retry, timeout=max(5.0, 4 * rules.disarm_retry))
        return False

    async def _hand_over_landing(self, why: str, timeout: float) -> None:
        """NAV_LAND: the autopilot lands and disarms by itself; the flight ends non-zero."""
        service, status = self.service, self.service.status
        service.event(f"{why}: landing handed to the autopilot (NAV_LAND)", mavlink.MAV_SEVERITY_WARNING)
        service.output_enabled = service.offboard_held = False
        command, params = self.mission.profile.land_command()
        with contextlib.suppress(FlightAborted):
            await service.command(command, *params, retries=1)
        disarmed = await service.vehicle_time_until(lambda: not status.armed, timeout)
        ending = "the autopilot disarmed" if disarmed else f"still armed after {timeout:g} s"
        raise FlightAborted(f"{why}; landing handed to the autopilot, {ending}")

    async def leave_safely(self, why: str) -> None:
        """Stopped mid-flight (`why`): ask the autopilot to land where it is; if it does not
        answer, stopping the setpoint stream makes it run its offboard-loss failsafe (hold, or land)."""
        service = self.service
        service.offboard_held = False
        if service.status.armed and not self.mission.on_ground() and not service.lost:
            command, params = service.profile.land_command() if service.profile else (mavlink.MAV_CMD_NAV_LAND, ())
            with contextlib.suppress(FlightAborted, VehicleLost):
                result = await service.command(command, *params, retries=1)
                asked = mavlink.enums["MAV_CMD"][command].name.removeprefix("MAV_CMD_")
                service.event(f"{why}: landing handed to the autopilot ({asked}, MAV_RESULT {result})")
        service.output_enabled = False
