"""How closely the emulated autopilot copies real PX4: one switch, as data.

``px4`` is the autopilot as measured on PX4 SITL (``docs/px4.md``, "measured on PX4 SITL");
``ideal`` is the plant as it was before those measurements: exact state at the control rate,
landed as soon as the physics rests on the ground, one ack per command, the torque setpoints
and the scenario-start command always there. The flight-control service of today lands by
z < 0.05 m, disarms once and uses torque output and MAV_CMD_USER_1 freely, so ``ideal`` stays
the default until it handles PX4's rules; flipping :data:`DEFAULT_FIDELITY` is the one-line
change that makes every ``fcplant`` (and every :class:`PlantConfig`) PX4-faithful.

Torque setpoints (SET_ACTUATOR_CONTROL_TARGET) and MAV_CMD_USER_1 are not PX4's (PX4 ≥ 1.14
drops the one, answers UNSUPPORTED to the other): at ``px4`` fidelity they exist only with the
:data:`TORQUE_EXTENSION`, which AUTOPILOT_VERSION advertises with :data:`EXTENSION_CAPABILITY`.
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from plant.autopilot.modes import Mode
from plant.catalogue import DEFAULT_FIDELITY, EXTENSIONS, TORQUE_EXTENSION

__all__ = [
    "ARDUCOPTER",
    "DEFAULT_FIDELITY",
    "EXTENSION_CAPABILITY",
    "EXTENSIONS",
    "FIDELITIES",
    "Fidelity",
    "TORQUE_EXTENSION",
    "fidelity_of",
]

# AUTOPILOT_VERSION.capabilities bit that says "torque setpoints taken": MAVLink's former
# MAV_PROTOCOL_CAPABILITY_SET_ACTUATOR_TARGET, value 1024 (bit 10, RESERVED3 in today's
# common.xml). Not 32: that is MAV_PROTOCOL_CAPABILITY_FTP, which PX4 sets.
EXTENSION_CAPABILITY = mavlink.MAV_PROTOCOL_CAPABILITY_RESERVED3

# AUTOPILOT_VERSION as PX4 SITL answers it (measured): 1.18.0, version type 0 (development).
_PX4_VERSION = (1 << 24) | (18 << 16)
_PX4_CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | mavlink.MAV_PROTOCOL_CAPABILITY_FTP
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
    | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)
_IDEAL_CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | EXTENSION_CAPABILITY
)


@dataclass(frozen=True)
class Fidelity:
    """What differs between the two behaviours, each point as measured on PX4 SITL.

    Attributes
    ----------
    boot_mode
        The mode after boot (PX4: AUTO.LOITER).
    estimator_timing
        ODOMETRY only once per estimator cycle (EKF2_PREDICT_US on whole IMU samples) and the
        land detector at that rate; otherwise every control period.
    land_detector
        "Landed" from PX4's land detector on the estimate and the thrust (disarm refused until
        then); otherwise the physics' resting on the ground.
    mode_acks
        COMMAND_ACKs per mode command (PX4: two, the receiver's and the commander's).
    refused_result
        MAV_RESULT of a refused arm/disarm (PX4: TEMPORARILY_REJECTED).
    offboard_needs_stream_disarmed
        DO_SET_MODE OFFBOARD refused without a setpoint stream while disarmed (PX4 accepts it
        and refuses the arming instead).
    odometry_velocity_ned
        ODOMETRY velocity in the local NED frame (child_frame_id LOCAL_NED), as PX4 sends it;
        otherwise body FRD.
    extensions_builtin
        The torque extension always on (ideal: today's plant).
    no_rc
        PX4 without a remote control: HEARTBEAT.base_mode carries the mode's flags, and the
        offboard-loss action "position" (which needs sticks) becomes a return (measured: AUTO.RTL).
    version, capabilities
        AUTOPILOT_VERSION's flight_sw_version and capabilities (the extension bit added when on).
    ardupilot
        ArduCopter's dialect instead of PX4's (:mod:`plant.autopilot.ardupilot`): its mode
        numbers, heartbeat, acks, parameters (C-cast), streams off until asked, GUIDED rules.
    """

    name: str
    boot_mode: Mode
    estimator_timing: bool
    land_detector: bool
    mode_acks: int
    refused_result: int
    offboard_needs_stream_disarmed: bool
    odometry_velocity_ned: bool
    extensions_builtin: bool
    no_rc: bool
    version: int
    capabilities: int
    ardupilot: bool = False

    def extensions(self, asked: tuple[str, ...]) -> frozenset[str]:
        """The extensions on: the ones asked for, or all of them where they are built in."""
        return frozenset(EXTENSIONS if self.extensions_builtin else asked)


FIDELITIES = {
    "ideal": Fidelity(
        "ideal",
        Mode.POSCTL,
        estimator_timing=False,
        land_detector=False,
        mode_acks=1,
        refused_result=mavlink.MAV_RESULT_DENIED,
        offboard_needs_stream_disarmed=True,
        odometry_velocity_ned=False,
        extensions_builtin=True,
        no_rc=False,
        version=(1 << 24) | (15 << 16) | 255,
        capabilities=_IDEAL_CAPABILITIES,
    ),
    "px4": Fidelity(
        "px4",
        Mode.AUTO_LOITER,
        estimator_timing=True,
        land_detector=True,
        mode_acks=2,
        refused_result=mavlink.MAV_RESULT_TEMPORARILY_REJECTED,
        offboard_needs_stream_disarmed=False,
        odometry_velocity_ned=True,
        extensions_builtin=False,
        no_rc=True,
        version=_PX4_VERSION,
        capabilities=_PX4_CAPABILITIES,
    ),
}

# ArduCopter as measured on its SITL (docs/ardupilot.md): 4.8.0-dev, capabilities 64495
ARDUCOPTER = Fidelity(
    "ardupilot",
    Mode.STABILIZE,
    estimator_timing=False,
    land_detector=False,
    mode_acks=1,
    refused_result=mavlink.MAV_RESULT_FAILED,
    offboard_needs_stream_disarmed=False,
    odometry_velocity_ned=True,
    extensions_builtin=False,
    no_rc=True,
    version=0x04080000,
    capabilities=64495,
    ardupilot=True,
)


def fidelity_of(autopilot: str, fidelity: str) -> Fidelity:
    """The behaviour of a dialect: PX4's at ``fidelity``, or ArduCopter's (one: as measured)."""
    return ARDUCOPTER if autopilot == "ardupilot" else FIDELITIES[fidelity]
