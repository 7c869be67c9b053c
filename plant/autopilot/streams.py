"""The autopilot's links as channels, and the telemetry each one streams.

A :class:`Channel` is one link with its own message intervals (SET_MESSAGE_INTERVAL is per
link, as in PX4); the encoders are :mod:`plant.autopilot.telemetry`'s. Wiring only: which
message is due when is decided here from the intervals, what it says by the encoders.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

from plant.autopilot import telemetry
from plant.autopilot.config import COMPONENT_ID, SYSTEM_ID, PlantConfig, default_rates
from plant.autopilot.fidelity import EXTENSION_CAPABILITY, TORQUE_EXTENSION
from plant.autopilot.vehicle import Vehicle
from plant.link import MavlinkLink, TlogWriter

__all__ = ["Channel", "heartbeat", "open_channels", "send_due", "send_requested", "snapshot"]


@dataclass
class Channel:
    """One link with its own telemetry intervals."""

    name: str  # "api" or "gcs"
    link: MavlinkLink
    intervals: dict[int, float]  # message id → period [s, simulation time]
    next_due: dict[int, float] = field(default_factory=dict)

    def set_interval(self, message_id: int, interval_us: float, vehicle: Vehicle) -> bool:
        """SET_MESSAGE_INTERVAL: 0 the default rate, < 0 off, else the period [µs]; whether taken."""
        if message_id not in telemetry.ENCODERS or not math.isfinite(interval_us):
            return False
        if interval_us == 0:  # the default rate: none on ArduCopter
            defaults = default_rates(vehicle.fidelity, self.name)
            self.intervals[message_id] = 1.0 / defaults[message_id] if message_id in defaults else 0.0
        elif interval_us < 0:
            self.intervals[message_id] = 0.0  # −1: stop the stream
        else:
            self.intervals[message_id] = interval_us * 1e-6
        self.next_due[message_id] = vehicle.core.state.t
        return True


async def open_channels(config: PlantConfig, vehicle: Vehicle, tlog: TlogWriter | None) -> list[Channel]:
    """The API and GCS links the configuration names (raises LinkUrlError for a bad or busy address)."""
    links = (("api", config.api, config.api_rx_limit_hz), ("gcs", config.gcs, config.gcs_rx_limit_hz))
    streams: dict[tuple[int, int, int], int] = {}  # one replay memory for both links
    channels = []
    for link_id, (name, url, limit) in enumerate(links):  # the link id signs: API 0, GCS 1
        if url is None:
            continue
        link = await MavlinkLink.open(
            url,
            system=SYSTEM_ID,
            component=COMPONENT_ID,
            tlog=tlog,
            signing_key=config.signing_key,
            signing_link_id=link_id,
            signing_streams=streams,
            rx_rate_limit=limit,
        )
        rates = default_rates(vehicle.fidelity, name)
        channels.append(Channel(name, link, {k: 1.0 / hz for k, hz in rates.items()}))
    return channels


def snapshot(vehicle: Vehicle, channels: list[Channel], rejected_setpoints: int) -> telemetry.Snapshot:
    """What telemetry reports now."""
    stats = [c.link.stats for c in channels]
    return telemetry.Snapshot(
        state=vehicle.core.state,
        inner=vehicle.core.status,
        modes=vehicle.modes,
        landed=vehicle.landed,
        estimate=vehicle.estimate or vehicle.core.state,
        odometry_velocity_ned=vehicle.fidelity.odometry_velocity_ned,
        rejected_setpoints=rejected_setpoints,
        saturated_steps=vehicle.core.simulator.saturation.saturated_steps,
        rx_bad_bytes=sum(s.rx_bad_bytes for s in stats),
        rx_dropped=sum(s.rx_dropped for s in stats),
    )


def heartbeat(mav: mavlink.MAVLink, vehicle: Vehicle) -> mavlink.MAVLink_message:
    """The dialect's HEARTBEAT."""
    if vehicle.fidelity.ardupilot:
        return telemetry.copter_heartbeat(mav, vehicle.modes, vehicle.landed)
    return telemetry.heartbeat(mav, vehicle.modes, vehicle.fidelity.no_rc)


def send_due(
    channels: list[Channel], vehicle: Vehicle, every_step: Channel | None, current: Callable[[], telemetry.Snapshot]
) -> None:
    """Send each channel's streams that are due at the vehicle's time; ``every_step`` sends ODOMETRY
    with every new estimate, whatever its interval (lockstep: it answers the setpoints)."""
    now = vehicle.core.state.t
    shot: telemetry.Snapshot | None = None
    for channel in channels:
        for message_id, interval in channel.intervals.items():
            due = channel.next_due.get(message_id, 0.0)
            odometry = message_id == mavlink.MAVLINK_MSG_ID_ODOMETRY
            if odometry and not vehicle.new_estimate:
                continue  # PX4 sends ODOMETRY only with a new estimate
            if (
                message_id == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
                and vehicle.fidelity.ardupilot
                and now < float(vehicle.values["SIM_EKF_READY_S"])
            ):
                continue  # ArduCopter: no local position before the EKF has one
            odometry_now = channel is every_step and odometry
            if not odometry_now and (interval <= 0.0 or now + 1e-9 < due):
                continue
            if not odometry_now:
                channel.next_due[message_id] = due + interval if due + interval > now else now + interval
            shot = shot or current()
            channel.link.send(telemetry.ENCODERS[message_id](channel.link.mav, shot))


def send_requested(
    channel: Channel, vehicle: Vehicle, message_id: int, current: Callable[[], telemetry.Snapshot]
) -> None:
    """REQUEST_MESSAGE's answer (or AUTOPILOT_VERSION for REQUEST_AUTOPILOT_CAPABILITIES)."""
    mav = channel.link.mav
    if message_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
        capabilities = vehicle.fidelity.capabilities
        if TORQUE_EXTENSION in vehicle.extensions:
            capabilities |= EXTENSION_CAPABILITY
        channel.link.send(telemetry.autopilot_version(mav, vehicle.fidelity.version, capabilities))
    elif message_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
        channel.link.send(heartbeat(mav, vehicle))
    else:
        channel.link.send(telemetry.ENCODERS[message_id](mav, current()))
