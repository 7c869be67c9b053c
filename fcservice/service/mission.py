"""The mission: the flow of a flight, from the vehicle's first heartbeat to disarmed.

wait for the vehicle's heartbeat (saying so, within --connect-timeout) → its profile (HEARTBEAT's
autopilot) → message intervals → its first state (the profile's bound: ArduPilot's needs its
EKF's origin) → AUTOPILOT_VERSION → the vehicle's parameters the profile checks (ArduPilot's
thrust semantics: refused before arming, or set with the user's consent) → stream setpoints →
offboard, confirmed by HEARTBEAT → arm (a refusal asked again while the profile is patient) →
spool up (the profile's) → take off to the scenario's start → hold 2 s → scenario time 0
(MAV_CMD_USER_1: the vehicle's disturbances) → fly the scenario (or hold, following a ground
station's SET_POSITION_TARGET_LOCAL_NED) → land → disarm. The decisions on the way are
`mission_rules`' (pure); this module waits, asks and acts on them.

The references of each phase come from `fcservice.guidance.phases`; what to send and how to
tell what the vehicle did from `fcservice.service.vehicle` (the profile). The flow restarts from
the top after a link loss (`VehicleLost`); a step the vehicle refuses ends it (`FlightAborted`).
Every wait is on vehicle time (the state's timestamps, so a vehicle faster or slower than real
time is flown the same), bounded by a wall-clock time-out.

The landing and disarm are `landing`'s.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from typing import TYPE_CHECKING, Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from fcservice.control.vehicle import NominalVehicle
from fcservice.guidance import phases
from fcservice.service.landing import Landing
from fcservice.service.mission_rules import (
    FIRST_WAIT_NOTE,
    ground_station_target,
    next_wait_note,
    resume_from,
    start_pose,
)
from fcservice.service.outcome import FlightAborted, NoVehicle, OffboardLeft, OutputRefused, StateLost, VehicleLost
from fcservice.service.supervisor import Supervisor
from fcservice.service.vehicle.profile import AutopilotProfile
from fcservice.service.vehicle.status import VehicleStatus
from plant.frames import quat_to_euler
from plant.link import MavlinkLink
from plant.scenario import scenario_index, scenario_names

if TYPE_CHECKING:
    from fcservice.service.app import FlightService

__all__ = ["Mission", "VehicleLost", "FlightAborted", "NoVehicle", "OutputRefused", "StateLost", "OffboardLeft"]

log = logging.getLogger(__name__)

_STREAM_BEFORE_OFFBOARD = 1.0  # s of setpoints before offboard (PX4 wants a live stream)
_SETTLE_BEFORE_SCENARIO = 2.0  # s at the start state before t = 0 (scenarios.md)
_OFFBOARD_CONFIRM = 3.0  # s of vehicle time for HEARTBEAT to show the offboard mode
_SPOOL_UP = 10.0  # s of vehicle time for the motors' spool-up (ArduCopter: ~2 s measured)
_ON_GROUND_HEIGHT = 0.15  # m: a start lower than this is on the ground (`on_ground`'s estimate)
NO_DISTURBANCES = "this vehicle cannot apply the scenario's disturbances"


class Mission:
    """The flow of one flight on the shell `service` (its link, status and control loop)."""

    def __init__(self, service: FlightService) -> None:
        self.service = service
        self.flown = False  # the scenario (or hold) is complete: only landing is left
        self.armed = False  # the vehicle was armed in offboard: something was flown
        self.follow_target: phases.Hold | None = None
        self._disturbances_said = False
        self.landing = Landing(self)

    # ------------------------------------------------------------------ helpers

    @property
    def _status(self) -> VehicleStatus:
        return self.service.status

    @property
    def profile(self) -> AutopilotProfile:
        """The vehicle's profile (its heartbeat names it before the flow asks anything of it)."""
        profile = self.service.profile
        if profile is None:
            raise FlightAborted(self.service.notes.get("autopilot", "the vehicle's autopilot has no profile"))
        return profile

    @property
    def _link(self) -> MavlinkLink:
        link = self.service.link
        assert link is not None  # the shell opens it before the mission starts
        return link

    def position(self) -> np.ndarray:
        assert self._status.state is not None
        return np.asarray(self._status.state.position, dtype=float)

    def yaw(self) -> float:
        assert self._status.state is not None
        return float(quat_to_euler(self._status.state.quaternion)[2])

    def on_ground(self) -> bool:
        """The autopilot's landed state when it reports one; else the estimate near the ground."""
        landed = self.service.profile.landed(self._status.landed_state) if self.service.profile else None
        if landed is not None:
            return landed
        return self._status.state is None or float(self._status.state.position[2]) < _ON_GROUND_HEIGHT

    @property
    def gimbal(self) -> bool:
        return self.service.scenario is not None and self.service.scenario.rig == "gimbal"

    # ------------------------------------------------------------------ the flow

    async def wait_for_vehicle(self) -> None:
        """Until the vehicle's heartbeat is heard, saying so after a second and every few
        seconds; NoVehicle after --connect-timeout (0: no limit)."""
        service, started = self.service, time.monotonic()
        timeout = service.options.connect_timeout
        next_note = FIRST_WAIT_NOTE
        while self._status.system is None:
            waited = time.monotonic() - started
            if timeout and waited >= timeout:
                raise NoVehicle(
                    f"no heartbeat from the vehicle on {service.options.vehicle_url} "
                    f"within {timeout:g} s (--connect-timeout)"
                )
            if waited >= next_note:
                service.event(f"waiting for the vehicle's heartbeat on {service.options.vehicle_url} ({waited:.0f} s)")
                next_note = next_wait_note(waited)
            await asyncio.sleep(0.05)

    async def run(self) -> None:
        """The flow of one attempt (restarted from the top after a link loss)."""
        service, status = self.service, self._status
        service.begin_attempt()
        await self.wait_for_vehicle()
        await service.until(lambda: not service.lost, timeout=None)
        profile = self.profile
        service.event(f"vehicle {status.system}/{status.component} found ({profile.name})")
        rate = int(service.store["FC_RATE_HZ"])
        for message_id, interval in profile.message_intervals(rate):
            await service.command_ok("message interval", mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, message_id, interval)
        await self._wait_for_state()
        await self._ask_capabilities()
        await self._prepare()
        service.control.restart_timing()

        resume = resume_from(self.flown, self.gimbal, self.on_ground(), status.armed)
        if resume == "done":
            service.finish("landed")  # the loss came after the flight: nothing is left to do
            return
        if resume == "ground":
            service.phase = phases.Idle(self.yaw())
        else:  # still flying after a link loss (or on the rig): hold where it is
            service.supervisor = Supervisor(service.store, self.gimbal)
            service.phase = phases.Hold(
                None if self.gimbal else tuple(self.position()), 0.0 if self.gimbal else self.yaw()
            )
        service.output_enabled = True
        await service.sim_wait(_STREAM_BEFORE_OFFBOARD, timeout=10.0)
        await self._enter_offboard()
        if not status.armed:
            await self._arm()
        self.armed = True

        if not self.flown and not self.gimbal:
            await self._spool_up()
        if self.flown:
            pass  # the loss came after the scenario: land from where it holds
        elif self.gimbal:
            service.phase = phases.Hold(None, 0.0)
        else:
            await self._go_to_start()
        if not self.flown:
            await service.sim_wait(_SETTLE_BEFORE_SCENARIO, timeout=60.0)
            if service.scenario is None:
                await self._hold_until_stopped()
            else:
                await self._fly_scenario()
            self.flown = True
        if self.gimbal:
            # On the test stand the vehicle never "lands": disarm it as an operator would, forced.
            await service.command_ok(
                "disarming", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, *profile.disarm_params(forced=True)
            )
            service.output_enabled = False
            service.event("disarmed")
            service.finish("landed")
            return
        await self.landing.land()

    async def _wait_for_state(self) -> None:
        """Until the vehicle's first state (the profile says what it waits for: ArduPilot's
        position needs its EKF's origin), saying so every few seconds; FlightAborted after the
        profile's bound."""
        service, profile = self.service, self.profile
        started, next_note = time.monotonic(), FIRST_WAIT_NOTE
        while self._status.state is None:
            service.check_link()
            waited = time.monotonic() - started
            if waited >= profile.ready_timeout:
                raise FlightAborted(
                    f"the vehicle never became ready: no {profile.ready_what} within {profile.ready_timeout:g} s"
                )
            if waited >= next_note:
                service.event(f"waiting for {profile.ready_what} ({waited:.0f} s)")
                next_note = next_wait_note(waited)
            await asyncio.sleep(0.05)

    async def _prepare(self) -> None:
        """The vehicle's parameters the profile needs read (C-cast or bytewise, as the profile
        says), its decision on them: a refusal ends the flight before arming (exit 2); a change
        it names (only with the user's consent) is set and read back."""
        service, profile, status = self.service, self.profile, self._status
        if not profile.vehicle_params:
            return
        for name in profile.vehicle_params:
            await self._read_vehicle_param(name)
        model = NominalVehicle()
        preparation = profile.prepare(
            {name: status.params[name] for name in profile.vehicle_params},
            model.mass * model.gravity / model.thrust_max,
            service.options.set_raw_thrust,
        )
        if preparation.refusal is not None:
            raise OutputRefused(preparation.refusal)
        for name, value in preparation.changes.items():
            link = self._link
            link.send(
                link.mav.param_set_encode(
                    *status.target,
                    name.encode(),
                    profile.param_carried(value, status.param_types[name]),
                    status.param_types[name],
                )
            )
            status.params.pop(name)
            await self._read_vehicle_param(name)
            if status.params[name] != value:
                raise FlightAborted(f"the vehicle kept {name} = {status.params[name]:g}, not {value:g}")
        for note in preparation.notes:
            service.notes.setdefault("vehicle", "")
            service.notes["vehicle"] = "; ".join(filter(None, (service.notes["vehicle"], note)))
            service.event(note)

    async def _read_vehicle_param(self, name: str) -> None:
        """PARAM_REQUEST_READ until its PARAM_VALUE is heard (three tries, one second each)."""
        service, status = self.service, self._status
        for _ in range(3):
            if name in status.params:
                return
            self._link.send(self._link.mav.param_request_read_encode(*status.target, name.encode(), -1))
            with contextlib.suppress(TimeoutError):
                await service.until(lambda: name in status.params, timeout=1.0)
        if name not in status.params:
            raise FlightAborted(f"the vehicle never answered a read of its parameter {name}")

    async def _ask_capabilities(self) -> None:
        """AUTOPILOT_VERSION (its capabilities say which setpoints the autopilot takes); a
        vehicle that does not answer is flown on what its heartbeat shows."""
        service = self.service
        if self._status.capabilities is None:
            with contextlib.suppress(FlightAborted):
                await service.command(
                    mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, retries=1
                )
            with contextlib.suppress(TimeoutError):
                await service.until(lambda: self._status.capabilities is not None, timeout=1.0)
        if self.torque_output:
            support = self.profile.torque_support(self._status.capabilities)
            if support.able is False:
                raise OutputRefused(f"torque output: the vehicle cannot take torque setpoints ({support.why})")

    @property
    def torque_output(self) -> bool:
        return self.gimbal or int(self.service.store["FC_OUTPUT"]) == 1

    async def _enter_offboard(self) -> None:
        """Ask for offboard and wait for HEARTBEAT to show it: an ACCEPTED ack alone is no proof
        (PX4 accepts the mode, then stays out of it when it cannot take the stream)."""
        service, status, profile = self.service, self._status, self.profile
        if self.torque_output and not status.armed and profile.in_offboard(status.custom_mode):
            # an offboard left over from an earlier flight proves nothing about our request:
            # leave it first, so the heartbeat's confirmation is of this one
            hold, hold_params = profile.hold_command()
            with contextlib.suppress(FlightAborted):
                await service.command(hold, *hold_params)
            with contextlib.suppress(TimeoutError):
                await service.sim_wait_for(
                    lambda: not profile.in_offboard(status.custom_mode), _OFFBOARD_CONFIRM, timeout=10.0
                )
        command, params = profile.offboard_command()
        await service.command_ok("offboard", command, *params)
        try:
            await service.sim_wait_for(lambda: profile.in_offboard(status.custom_mode), _OFFBOARD_CONFIRM, timeout=10.0)
        except TimeoutError:
            mode = f"custom mode 0x{status.custom_mode:08x}"
            if self.torque_output:
                support = profile.torque_support(status.capabilities)
                raise OutputRefused(
                    f"torque output: the vehicle accepted offboard but never entered it "
                    f"({mode}): it does not take SET_ACTUATOR_CONTROL_TARGET; {support.why}"
                ) from None
            raise FlightAborted(f"offboard accepted but the heartbeat never showed it ({mode})") from None
        service.event("offboard (confirmed by the heartbeat)")
        service.offboard_held = True

    async def _arm(self) -> None:
        """Arm; in torque output a refusal means the autopilot does not fly torque setpoints
        (measured on PX4 SITL 1.18: it advertises SET_ACTUATOR_TARGET in AUTOPILOT_VERSION and
        enters offboard on a SET_ACTUATOR_CONTROL_TARGET stream, then refuses to arm)."""
        service, patience = self.service, self.profile.arming_patience
        result = await service.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        since = self._status.state_time
        while result == mavlink.MAV_RESULT_FAILED and self._status.state_time - since < patience:
            # its pre-arm checks still running (the vehicle's STATUSTEXT says which): ask again
            if int(self._status.state_time - since) % 5 == 0:
                service.event(f"arming refused (MAV_RESULT {result}); asking again for up to {patience:g} s")
            await service.sim_wait(1.0, timeout=10.0)
            result = await service.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            if self.torque_output:
                support = self.profile.torque_support(self._status.capabilities)
                raise OutputRefused(
                    f"torque output: the vehicle refused to arm with torque setpoints "
                    f"(MAV_RESULT {result}): it does not fly SET_ACTUATOR_CONTROL_TARGET "
                    f"(PX4 1.14 and later have no handler for it; {support.why})"
                )
            raise FlightAborted(f"arming refused by the vehicle (MAV_RESULT {result})")
        service.event("armed")

    async def _spool_up(self) -> None:
        """Landed, on an autopilot that spools its motors up before it takes off (the profile's
        `spool_thrust`): its small thrust until the autopilot reports in the air, so no law
        winds up against a vehicle that cannot move yet; bounded, then the law takes off anyway."""
        service, profile = self.service, self.profile
        if not profile.spool_thrust or profile.position_control or not self.on_ground():
            return
        profile.spooling = True
        try:
            spun = await self.service.vehicle_time_until(
                lambda: profile.landed(self._status.landed_state) is False, _SPOOL_UP
            )
        finally:
            profile.spooling = False
        service.event(
            "motors spooled up: the vehicle reports in the air"
            if spun
            else f"the vehicle did not report in the air within {_SPOOL_UP:g} s of spool-up thrust"
        )

    async def _autopilot_takeoff(self, height: float) -> None:
        """From the ground, when the autopilot's own position controller takes no targets there
        (ArduCopter's GUIDED: the profile's `takeoff_command`): its take-off to `height`, the
        targets held back (`taking_off`) until it reports in the air; bounded as the spool-up."""
        service, profile = self.service, self.profile
        takeoff = profile.takeoff_command(height)
        if takeoff is None or not self.on_ground():
            return
        profile.taking_off = True
        try:
            await service.command_ok("take-off", takeoff[0], *takeoff[1])
            airborne = await service.vehicle_time_until(
                lambda: profile.landed(self._status.landed_state) is False, _SPOOL_UP
            )
        finally:
            profile.taking_off = False
        if not airborne:
            raise FlightAborted(f"the autopilot's take-off did not leave the ground within {_SPOOL_UP:g} s")
        service.event(f"the autopilot took off (NAV_TAKEOFF to {height:.2f} m): its position controller flies")

    async def _go_to_start(self) -> None:
        service = self.service
        start, yaw = start_pose(service.scenario, self.position(), self.yaw(), float(service.store["FC_HOLD_ALT"]))
        if start[2] > _ON_GROUND_HEIGHT:
            await self._autopilot_takeoff(float(start[2]))
        if service.supervisor is None:
            service.supervisor = Supervisor(service.store, self.gimbal)
        service.phase = phases.transit(self.position(), start, yaw, self._status.state_time)
        service.event("taking off" if self.on_ground() else "going to the start")
        await service.until(
            lambda: (
                not isinstance(service.phase, phases.Transit)
                or phases.transit_done(service.phase, self._status.state_time)
            ),
            timeout=120.0,
        )
        service.phase = phases.Hold(tuple(start), yaw)

    async def _fly_scenario(self) -> None:
        service = self.service
        scenario = service.scenario
        assert scenario is not None and service.supervisor is not None
        index = scenario_index(service.scenario_name) if service.scenario_name in scenario_names() else -1
        duration = service.options.duration if service.options.duration is not None else scenario.duration
        t0 = service.control.start_scenario_time(index, log_until=duration)
        service.phase = phases.Flying(scenario, t0)
        ack = asyncio.create_task(service.command(mavlink.MAV_CMD_USER_1, index, retries=1), name="scenario-start")
        # a flight restarted by a link loss never awaits it: its outcome is then of no interest
        ack.add_done_callback(lambda task: task.cancelled() or task.exception())
        service.event(f"scenario {scenario.name}: t = 0", scenario=scenario.name)
        reference = phases.phase_reference(service.phase, t0)
        if reference is not None and reference.position is not None:  # a start on the ground
            await self._autopilot_takeoff(float(reference.position[2]))
        last_report = 0.0
        async with asyncio.timeout(max(60.0, 20 * duration)):
            while self._status.state_time - t0 < duration and not service.stop_requested:
                service.check_link()
                t = self._status.state_time - t0
                if t - last_report >= 5.0:
                    last_report = t
                    service.progress(f"  t = {t:5.1f} / {duration:g} s  {service.control.label}")
                await asyncio.sleep(0.01)
        with contextlib.suppress(FlightAborted, VehicleLost):
            result = await ack
            if result == mavlink.MAV_RESULT_UNSUPPORTED:
                self._say_no_disturbances()
            elif result != mavlink.MAV_RESULT_ACCEPTED:
                service.event(f"the vehicle did not accept the scenario start (MAV_RESULT {result})")
        service.event(f"scenario done at t = {self._status.state_time - t0:.2f} s")

    def _say_no_disturbances(self) -> None:
        """Once per run, plainly: the console, run.json and (through it) the report."""
        if self._disturbances_said:
            return
        self._disturbances_said = True
        self.service.notes["disturbances"] = NO_DISTURBANCES + " (MAV_CMD_USER_1 answered UNSUPPORTED)"
        self.service.event(
            NO_DISTURBANCES + " (it answered the scenario start UNSUPPORTED)", mavlink.MAV_SEVERITY_WARNING
        )

    async def _hold_until_stopped(self) -> None:
        service = self.service
        duration = service.options.duration if service.options.duration is not None else math.inf
        t0 = service.control.start_scenario_time(-1, log_until=duration)
        service.event("holding; a ground station may send SET_POSITION_TARGET_LOCAL_NED")
        while self._status.state_time - t0 < duration and not service.stop_requested:
            service.check_link()
            if (
                isinstance(service.phase, phases.Transit)
                and self.follow_target is not None
                and phases.transit_done(service.phase, self._status.state_time)
            ):
                service.phase = self.follow_target
            await asyncio.sleep(0.01)

    # ------------------------------------------------------------------ a ground station's target

    def follow(self, msg: Any) -> None:
        """A ground station's position target (LOCAL_NED) becomes the hold target: the vehicle
        moves there along a transit from the current reference (hold mode, once holding)."""
        service = self.service
        holding = (
            service.scenario is None
            and service.scenario_time is not None
            and isinstance(service.phase, (phases.Hold, phases.Transit))
        )
        if not holding:
            return
        now = self._status.state_time
        current = phases.phase_reference(service.phase, now)
        assert current is not None and current.position is not None
        target = ground_station_target(msg, current)
        if target is None or target == self.follow_target:
            return  # a ground station streams its target: the same one changes nothing
        assert target.position is not None
        service.phase = phases.transit(current.position, np.asarray(target.position), target.yaw, now)
        self.follow_target = target
