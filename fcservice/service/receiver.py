"""The ``mavlink-rx`` task's work: every frame heard, judged (`vehicle.trust`: is it the vehicle's?)
and put where it belongs — `VehicleStatus`, the profile's state, the commander's acks, the
parameter server, the mission's ground-station target. Wiring; the decisions are the vehicle
room's (`trust`, `watchdog`, the profile)."""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import common as mavlink

from fcservice.service.param_server import handle_param_message
from fcservice.service.statustext import printable
from fcservice.service.vehicle import trust, watchdog
from fcservice.service.vehicle.profile import NoProfileError, profile_for, profile_named
from plant.link import Received

if TYPE_CHECKING:
    from fcservice.service.app import FlightService

__all__ = ["Receiver"]

_MAX_SPOOFERS = 1024  # spoofing addresses remembered (the oldest forgotten first)


class Receiver:
    """What the vehicle (and anyone else on the link) says, into the shell `service`."""

    def __init__(self, service: FlightService) -> None:
        self.service = service
        self.spoofers: dict[trust.Address, None] = {}  # addresses caught spoofing (insertion-ordered set)

    def _signed_enough(self, rx: Received) -> bool:
        """Signed, when we sign (the link lets unsigned heartbeats through, as PX4 does)."""
        link = self.service.link
        return link is None or not link.signing or bool(rx.raw[2] & mavlink.MAVLINK_IFLAG_SIGNED)

    def refuse(self, what: str, rx: Received) -> None:
        """Count a frame not obeyed; say so on the 1st, 10th, 100th, … of each kind (bounded output)."""
        refused = self.service.refused
        refused[what] += 1
        count = refused[what]
        if count == 10 ** int(math.log10(count)):
            self.service.event(f"ignored {what} from {rx.addr[0]}:{rx.addr[1]} ({count} so far)")

    def dispatch(self, rx: Received) -> None:
        """One frame heard."""
        service, status = self.service, self.service.status
        msg, kind, now = rx.msg, rx.msg.get_type(), time.monotonic()
        header = msg.get_header()
        ids = (header.srcSystem, header.srcComponent)
        if kind == "HEARTBEAT" and trust.is_autopilot_heartbeat(msg.autopilot, msg.type) and self._signed_enough(rx):
            identity = trust.adopted(status.identity, trust.Identity(*ids, rx.addr), service.lost, self.spoofers)
            if identity is not None:
                if status.address is not None:
                    service.event(f"vehicle heard from {rx.addr[0]}:{rx.addr[1]} now")
                status.adopt(identity)
                self._choose_profile(msg.autopilot)
        known = status.identity
        from_vehicle = trust.is_vehicle(known, *ids, rx.addr, self._signed_enough(rx))
        if kind in trust.VEHICLE_MESSAGES and not from_vehicle:
            if trust.claims(known, *ids):
                self.refuse(f"spoofed {kind}", rx)
                if now - max(status.heartbeat_wall, status.telemetry_wall) < trust.HEARD_RECENTLY_S:
                    self.spoofers[rx.addr] = None  # heard from the vehicle meanwhile: a spoofer
                    if len(self.spoofers) > _MAX_SPOOFERS:
                        del self.spoofers[next(iter(self.spoofers))]
            return
        if kind == "HEARTBEAT":
            status.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            status.custom_mode = msg.custom_mode
            if service.offboard_held and service.offboard_left is None and service.profile is not None:
                service.offboard_left = watchdog.offboard_left(
                    service.profile.in_offboard(msg.custom_mode), msg.custom_mode, status.state_time
                )
            status.heartbeat_wall, status.heartbeat_sim = now, status.state_time
            service.lost = False
            return
        if from_vehicle:
            status.telemetry_wall = now
        profile = service.profile
        if profile is not None and kind in profile.state_messages:
            self._on_state(msg)
            return
        handler = getattr(self, f"_on_{kind.lower()}", None)
        if handler is not None:
            handler(msg, rx)
            return
        reply = handle_param_message(
            service.store,
            msg,
            flying=service.supervisor is not None,
            vehicle_encoding=profile.param_encoding if profile else "bytewise",
        )
        if reply is not None:
            service._apply_params(reply)

    def _choose_profile(self, autopilot: int) -> None:
        """The profile of the autopilot HEARTBEAT names (None, said once, when there is none)."""
        service = self.service
        if autopilot == service.status.autopilot and service.profile is not None:
            return
        service.status.autopilot = autopilot
        try:
            forced = service.options.autopilot
            service.profile = profile_for(autopilot) if forced == "auto" else profile_named(forced)
            service.profile.position_control = service.options.baseline is not None
        except NoProfileError as exc:
            service.profile, service.notes["autopilot"] = None, str(exc)
            service.event(str(exc), mavlink.MAV_SEVERITY_CRITICAL)

    def _on_state(self, msg: Any) -> None:
        """One of the profile's state messages: a new state once the profile has a whole one."""
        service, status = self.service, self.service.status
        assert service.profile is not None
        try:
            joined = service.profile.state_from(msg)
        except ValueError:
            return  # an invalid state from the vehicle is not flown on
        if joined is None:
            return
        t, state = joined
        if watchdog.clock_restarted(t, status.state_time):
            service.event("vehicle clock restarted", sim_time=t)
            service._declare_lost()
            status.heartbeat_wall = -math.inf
        if t != status.state_time:
            status.state, status.state_time = state, t
            service.state_arrived()

    def _on_extended_sys_state(self, msg: Any, rx: Received) -> None:
        self.service.status.landed_state = msg.landed_state

    def _on_param_value(self, msg: Any, rx: Received) -> None:
        """One of the vehicle's own parameters (the profile reads some before arming)."""
        profile, status = self.service.profile, self.service.status
        if profile is not None:
            name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
            status.params[name.rstrip("\x00")] = profile.param_value(msg.param_value, msg.param_type)
            status.param_types[name.rstrip("\x00")] = int(msg.param_type)

    def _on_autopilot_version(self, msg: Any, rx: Received) -> None:
        self.service.status.capabilities = int(msg.capabilities)

    def _on_command_ack(self, msg: Any, rx: Received) -> None:
        if not self.service.commander.on_ack(msg):
            self.refuse("COMMAND_ACK answering no command of ours", rx)

    def _on_statustext(self, msg: Any, rx: Received) -> None:
        self.service.event(f"vehicle: {printable(msg.text)}")

    def _on_set_position_target_local_ned(self, msg: Any, rx: Received) -> None:
        self.service.mission.follow(msg)
