"""PX4's flight-mode encoding and the autopilot's arming / OFFBOARD / failsafe rules, as pure data.

PX4 puts its mode in HEARTBEAT.custom_mode: the main mode in bits 16–23, the AUTO sub-mode in
bits 24–31 (PX4 `px4_custom_mode.h`). Ground stations and MAVSDK decode exactly that, so the
plant uses the same numbers.

The rules are PX4's offboard rules, decided by pure functions over an explicit
:class:`ModeState` (no I/O, no clocks read: every function takes the simulation time `now`):

- OFFBOARD can be entered only while setpoints arrive at ≥ 2 Hz (:data:`STREAM_MAX_GAP_S`);
- after ``offboard_loss_timeout`` without one the vehicle leaves OFFBOARD and runs the loss
  action (COM_OBL_RC_ACT): position hold (POSCTL), return (AUTO_RTL: to the arming point at
  the current height, then down), hold (AUTO_LOITER) or land (AUTO_LAND);
- disarming in the air needs the force code (21196), as in PX4;
- a takeoff that has reached its height holds there;
- a landing that has touched down disarms.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, replace

__all__ = [
    "ARM_DENIED_NO_STREAM",
    "ARM_DENIED_PX4",
    "FORCE_DISARM_MAGIC",
    "LossAction",
    "Mode",
    "ModeState",
    "Outcome",
    "PX4_MODES",
    "STREAM_MAX_GAP_S",
    "SystemStatus",
    "custom_mode",
    "decode_custom_mode",
    "on_landed",
    "on_takeoff_height",
    "on_setpoint",
    "on_tick",
    "request_arm",
    "request_mode",
    "stream_alive",
]

STREAM_MAX_GAP_S = 0.5  # 2 Hz: the slowest setpoint stream PX4 accepts for OFFBOARD entry
FORCE_DISARM_MAGIC = 21196  # COMPONENT_ARM_DISARM param2 that disarms even in flight


class Mode(enum.Enum):
    """Flight modes the plant flies. PX4 numbers its modes by :data:`PX4_MODES`; ArduCopter's
    (STABILIZE, GUIDED, GUIDED_NOGPS and its LAND / RTL / LOITER as the AUTO ones) by
    :data:`plant.autopilot.ardupilot.COPTER_MODES`."""

    POSCTL = "Position"
    AUTO_TAKEOFF = "Takeoff"
    AUTO_LOITER = "Hold"
    AUTO_RTL = "Return"
    AUTO_LAND = "Land"
    OFFBOARD = "Offboard"
    STABILIZE = "Stabilize"  # ArduCopter: the pilot's throttle, which without a radio is none
    GUIDED = "Guided"  # ArduCopter: attitude and position targets
    GUIDED_NOGPS = "Guided NoGPS"  # ArduCopter: attitude targets only

    @property
    def label(self) -> str:
        return self.value

    @property
    def base_mode_flags(self) -> int:
        """PX4's HEARTBEAT.base_mode flags of the mode, besides CUSTOM_MODE_ENABLED and SAFETY_ARMED
        (measured: AUTO.LOITER 28, OFFBOARD 16; POSCTL as PX4's commander sets it)."""
        stabilize, guided, auto, manual = 16, 8, 4, 64  # MAV_MODE_FLAG_*_ENABLED
        if self is Mode.OFFBOARD:
            return stabilize
        if self is Mode.POSCTL:
            return manual | stabilize | guided
        return auto | guided | stabilize

    @property
    def flies_targets(self) -> bool:
        """Whether the offboard program's setpoints fly the vehicle in this mode."""
        return self in (Mode.OFFBOARD, Mode.GUIDED, Mode.GUIDED_NOGPS)


# PX4's (main mode, sub mode) of each mode it has (`px4_custom_mode.h`)
PX4_MODES = {
    Mode.POSCTL: (3, 0),
    Mode.AUTO_TAKEOFF: (4, 2),
    Mode.AUTO_LOITER: (4, 3),
    Mode.AUTO_RTL: (4, 5),
    Mode.AUTO_LAND: (4, 6),
    Mode.OFFBOARD: (6, 0),
}


class LossAction(enum.IntEnum):
    """COM_OBL_RC_ACT values the plant implements (PX4's numbering)."""

    POSITION = 0
    RTL = 3
    LAND = 4
    HOLD = 5

    @property
    def mode(self) -> Mode:
        return {
            LossAction.POSITION: Mode.POSCTL,
            LossAction.RTL: Mode.AUTO_RTL,
            LossAction.LAND: Mode.AUTO_LAND,
            LossAction.HOLD: Mode.AUTO_LOITER,
        }[self]


class SystemStatus(enum.IntEnum):
    """HEARTBEAT.system_status values used (MAV_STATE)."""

    STANDBY = 3
    ACTIVE = 4
    CRITICAL = 5


def custom_mode(mode: Mode) -> int:
    """HEARTBEAT.custom_mode of ``mode`` in PX4's encoding."""
    main, sub = PX4_MODES[mode]
    return (main << 16) | (sub << 24)


def decode_custom_mode(value: int) -> Mode | None:
    """The mode of a PX4 custom_mode (as in HEARTBEAT or DO_SET_MODE param2/3), or None if unknown.

    A bare AUTO (sub mode 0) means the mission; the plant has none, so it is unknown.
    """
    main = (int(value) >> 16) & 0xFF
    sub = (int(value) >> 24) & 0xFF if main == 4 else 0  # PX4 ignores sub modes outside AUTO
    return next((mode for mode, number in PX4_MODES.items() if number == (main, sub)), None)


@dataclass(frozen=True)
class ModeState:
    """What the mode logic remembers. Times are simulation time [s]."""

    mode: Mode = Mode.POSCTL
    armed: bool = False
    failsafe: bool = False  # the offboard-loss action is running
    stream_start: float | None = None  # first setpoint of the current unbroken stream
    last_setpoint: float | None = None
    stream_count: int = 0

    @property
    def system_status(self) -> SystemStatus:
        if self.failsafe:
            return SystemStatus.CRITICAL
        return SystemStatus.ACTIVE if self.armed else SystemStatus.STANDBY


@dataclass(frozen=True)
class Outcome:
    """A request's answer: accepted or not, and the STATUSTEXT to say (empty: nothing)."""

    accepted: bool
    text: str = ""


def stream_alive(state: ModeState, now: float) -> bool:
    """True while setpoints arrive at ≥ 2 Hz: at least two, none more than 0.5 s apart."""
    return state.last_setpoint is not None and now - state.last_setpoint <= STREAM_MAX_GAP_S and state.stream_count >= 2


def on_setpoint(state: ModeState, now: float) -> ModeState:
    """A valid setpoint arrived at ``now``."""
    if state.last_setpoint is None or now - state.last_setpoint > STREAM_MAX_GAP_S:
        return replace(state, stream_start=now, last_setpoint=now, stream_count=1)
    return replace(state, last_setpoint=now, stream_count=state.stream_count + 1)


def request_mode(
    state: ModeState, mode: Mode, now: float, stream_needed_disarmed: bool = True
) -> tuple[ModeState, Outcome]:
    """A mode change asked for (DO_SET_MODE, SET_MODE, NAV_LAND, NAV_TAKEOFF).

    OFFBOARD needs a setpoint stream; PX4 (``stream_needed_disarmed`` False) asks for it only
    armed: disarmed it takes the mode and refuses the arming instead.
    """
    if mode is Mode.OFFBOARD and not stream_alive(state, now) and (state.armed or stream_needed_disarmed):
        return state, Outcome(False, "Switching to Offboard rejected: no setpoint stream (need >= 2 Hz)")
    if mode is Mode.AUTO_TAKEOFF and not state.armed:
        return state, Outcome(False, "Takeoff rejected: not armed")
    return replace(state, mode=mode, failsafe=False), Outcome(True)


ARM_DENIED_NO_STREAM = "Arming denied: Offboard without a setpoint stream"
ARM_DENIED_PX4 = "Arming denied: Resolve system health failures first"  # PX4's words for it


def request_arm(
    state: ModeState, arm: bool, force: bool, landed: bool, now: float, denied_text: str = ARM_DENIED_NO_STREAM
) -> tuple[ModeState, Outcome]:
    """COMPONENT_ARM_DISARM. Disarming in the air needs ``force``; arming in OFFBOARD a stream."""
    if arm:
        if state.armed:
            return state, Outcome(True)
        if state.mode is Mode.OFFBOARD and not stream_alive(state, now):
            return state, Outcome(False, denied_text)
        return replace(state, armed=True, failsafe=False), Outcome(True, "Armed")
    if not state.armed:
        return state, Outcome(True)
    if not landed and not force:
        return state, Outcome(False, "Disarming denied: not landed")
    return replace(state, armed=False, failsafe=False), Outcome(True, "Disarmed")


def on_tick(
    state: ModeState, now: float, offboard_loss_timeout: float, loss_action: LossAction, disarmed_too: bool = True
) -> tuple[ModeState, str]:
    """Run the offboard-loss failsafe; returns the new state and a STATUSTEXT ('' if none).

    PX4 (``disarmed_too`` False) stays in OFFBOARD while disarmed, stream or not.
    """
    if state.mode is not Mode.OFFBOARD or not (state.armed or disarmed_too):
        return state, ""
    last = state.last_setpoint
    if last is not None and now - last <= offboard_loss_timeout:
        return state, ""
    action = loss_action.mode
    new = replace(state, mode=action, failsafe=state.armed)
    return new, f"Failsafe: offboard lost, switching to {action.label}"  # ≤ 50 characters (STATUSTEXT)


def on_takeoff_height(state: ModeState) -> tuple[ModeState, str]:
    """The takeoff height is reached: hold there (PX4 goes to Hold after Takeoff)."""
    if state.mode is Mode.AUTO_TAKEOFF:
        return replace(state, mode=Mode.AUTO_LOITER), "Takeoff complete, holding"
    return state, ""


def on_landed(state: ModeState) -> tuple[ModeState, str]:
    """The vehicle is on the ground: a landing (or a return's) is complete, so disarm (PX4's land detector)."""
    if state.armed and state.mode in (Mode.AUTO_LAND, Mode.AUTO_RTL):
        return replace(state, armed=False, failsafe=False, mode=Mode.AUTO_LOITER), "Landing complete, disarmed"
    return state, ""
