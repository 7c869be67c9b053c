"""When the vehicle counts as gone, as pure decisions over what it last told us (`VehicleStatus`)
and the wall clock the shell reads: the link lost, the state stream stopped, offboard left by
the autopilot itself, the vehicle's clock started again."""

from __future__ import annotations

from fcservice.service.vehicle.status import VehicleStatus

__all__ = ["HEARTBEAT_LOSS_S", "STATE_LOSS_S", "link_lost", "state_stopped", "offboard_left", "clock_restarted"]

HEARTBEAT_LOSS_S = 3.0
#: s of wall time the vehicle may go on talking (heartbeat, other telemetry) without sending a
#: new state while setpoints stream: then the state stream has stopped (`StateLost`). Wall
#: time, as a stopped stream has no vehicle time of its own; measured against the vehicle's
#: other messages, so a stall of the service's own loop (all messages late alike) is no loss.
STATE_LOSS_S = 0.5
_CLOCK_BACK_S = 0.5  # s a state may go back in vehicle time before the vehicle counts as restarted


def link_lost(status: VehicleStatus, now: float) -> bool:
    """Silent for HEARTBEAT_LOSS_S of wall time, or no heartbeat for that long of both vehicle
    and wall time: a lockstep vehicle slower than real time still beats every vehicle second."""
    silent = now - max(status.heartbeat_wall, status.telemetry_wall)
    no_heartbeat = min(now - status.heartbeat_wall, status.state_time - status.heartbeat_sim)
    return silent > HEARTBEAT_LOSS_S or no_heartbeat > HEARTBEAT_LOSS_S


def state_stopped(status: VehicleStatus, state_wall: float, now: float, streams: frozenset[str]) -> str | None:
    """Why the state stream counts as stopped (the vehicle talks on, `streams` silent since
    `state_wall`), or None while it flows."""
    talking = max(status.heartbeat_wall, status.telemetry_wall)
    if talking - state_wall <= STATE_LOSS_S:
        return None
    return (
        f"the vehicle's {' + '.join(sorted(streams))} stream stopped at vehicle time "
        f"{status.state_time:.2f} s (nothing for {now - state_wall:.1f} s while the vehicle still talks)"
    )


def offboard_left(in_offboard: bool, custom_mode: int, state_time: float) -> str | None:
    """How the autopilot left offboard by itself (a heartbeat out of it while the mission holds
    offboard), or None."""
    if in_offboard:
        return None
    return (
        f"the vehicle left offboard by itself (custom mode 0x{custom_mode:08x}, "
        f"vehicle time {state_time:.2f} s): the autopilot has it"
    )


def clock_restarted(t: float, last_state_time: float) -> bool:
    """A state from well before the last one: the vehicle started again (a loss, so the flow
    restarts from the top)."""
    return t < last_state_time - _CLOCK_BACK_S
