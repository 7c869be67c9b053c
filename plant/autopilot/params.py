"""The plant's own parameters, declared once as data, and their MAVLink encoding.

The parameter protocol server (:mod:`plant.autopilot.server`), the CLI and the docs all read
:data:`PARAMETERS`. A parameter either applies at once (``live``) or needs the simulated
vehicle rebuilt (``rebuild``: model, rig, physics step, vehicle values, scenario), which the
server allows only while disarmed.

Each dialect shows its own list: :data:`PARAMETERS` (PX4's names) or
:data:`ARDUPILOT_PARAMETERS` (ArduCopter's: GUID_OPTIONS, GUID_TIMEOUT, ...); the fcplant
``SIM_*`` / ``VEH_*`` / ``MC_*`` ones are in both. INT32 values travel in PARAM_VALUE bytewise
toward PX4 (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE) and C-cast toward an ArduPilot
client, as ArduCopter sends them (8 → 8.0f, measured); PARAM_SET accepts both encodings.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any, Literal

from plant.autopilot.attitude_loop import AttitudeLoopGains
from plant.autopilot.modes import LossAction
from plant.params import VehicleParams
from plant.scenario import scenario_names

__all__ = [
    "ARDUPILOT_PARAMETERS",
    "MODELS",
    "PARAMETERS",
    "ParamError",
    "ParamSpec",
    "RIGS",
    "MAV_PARAM_TYPE_INT32",
    "MAV_PARAM_TYPE_REAL32",
    "attitude_gains",
    "decode_param_value",
    "default_values",
    "encode_param_value",
    "set_value",
    "spec_by_name",
    "vehicle_params",
]

MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9
MODELS = ("newton-euler", "thesis")  # SIM_MODEL values
RIGS = ("free", "gimbal")  # SIM_RIG values


class ParamError(ValueError):
    """A parameter value refused; the message says why (it goes to STATUSTEXT)."""


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name (≤ 16 characters), type, default, range, unit, what it does."""

    name: str
    kind: Literal["INT32", "REAL32"]
    default: float
    minimum: float
    maximum: float
    unit: str
    description: str
    applies: Literal["live", "rebuild"] = "live"
    choices: tuple[int, ...] = ()
    vehicle_field: str = ""  # the VehicleParams field it sets, for vehicle values

    @property
    def mav_type(self) -> int:
        return MAV_PARAM_TYPE_INT32 if self.kind == "INT32" else MAV_PARAM_TYPE_REAL32


def _vehicle(name: str, field_name: str, unit: str, description: str, low: float, high: float) -> ParamSpec:
    default = getattr(VehicleParams(), field_name)
    return ParamSpec(name, "REAL32", default, low, high, unit, description, "rebuild", vehicle_field=field_name)


_GAINS = AttitudeLoopGains()

_SIM = (
    ParamSpec(
        "SIM_SCENARIO",
        "INT32",
        -1,
        -1,
        len(scenario_names()) - 1,
        "",
        "Scenario index in the catalogue (-1: none); its world applies from MAV_CMD_USER_1",
        "rebuild",
    ),
    ParamSpec("SIM_DIST_EN", "INT32", 1, 0, 1, "", "Apply the scenario's disturbances and changes (1) or not (0)"),
    ParamSpec("SIM_MODEL", "INT32", 0, 0, 1, "", "Dynamics model: 0 newton-euler, 1 thesis (II.25-II.27)", "rebuild"),
    ParamSpec("SIM_RIG", "INT32", 0, 0, 1, "", "Rig: 0 free flight, 1 gimbal (attitude only)", "rebuild"),
    ParamSpec("SIM_DT", "REAL32", 1e-3, 1e-4, 1e-2, "s", "Physics step (RK4)", "rebuild"),
)
_PX4 = (
    ParamSpec("COM_OF_LOSS_T", "REAL32", 1.0, 0.1, 60.0, "s", "Offboard loss timeout"),
    ParamSpec(
        "COM_OBL_RC_ACT",
        "INT32",
        int(LossAction.POSITION),
        0,
        5,
        "",
        "Offboard loss action: 0 position hold (px4 fidelity: return, as PX4 without RC), 3 return, 4 land, 5 hold",
        choices=tuple(int(a) for a in LossAction),
    ),
    ParamSpec(
        "EKF2_PREDICT_US",
        "INT32",
        10_000,
        1_000,
        20_000,
        "us",
        "Estimator cycle asked for; taken in whole IMU samples (4 ms): 10000 gives 8 ms (px4 fidelity)",
    ),
    ParamSpec("MIS_TAKEOFF_ALT", "REAL32", 2.5, 0.5, 50.0, "m", "Takeoff height above the ground"),
    ParamSpec("MPC_LAND_SPEED", "REAL32", 0.7, 0.1, 2.0, "m/s", "Descent speed when landing"),
)
_VEHICLE = VehicleParams()
# ArduCopter's names and defaults as measured on its SITL (GUID_OPTIONS 0, GUID_TIMEOUT 3, ...);
# MOT_THST_HOVER is fcplant's vehicle's hover thrust (ArduCopter learns its own: 0.39 on the SITL)
_ARDUPILOT = (
    ParamSpec(
        "SIM_EKF_READY_S",
        "REAL32",
        29.0,
        0.0,
        120.0,
        "s",
        "fcplant: boot time until the EKF passes the arming checks (measured: arming accepted at 29 s)",
    ),
    ParamSpec(
        "GUID_OPTIONS",
        "INT32",
        0,
        0,
        2047,
        "",
        "Guided options; bit 3 (8): SET_ATTITUDE_TARGET thrust is "
        "raw thrust 0..1, else a climb-rate demand (0.5 holds the height)",
    ),
    ParamSpec("GUID_TIMEOUT", "REAL32", 3.0, 0.1, 5.0, "s", "Without a new target this long: level, climb rate 0"),
    ParamSpec(
        "MOT_THST_HOVER",
        "REAL32",
        _VEHICLE.weight / _VEHICLE.thrust_max,
        0.125,
        0.6875,
        "",
        "Hover thrust, the climb-rate loop's feed-forward",
    ),
    ParamSpec(
        "ARMING_SKIPCHK",
        "INT32",
        0,
        -1,
        2**31 - 1,
        "",
        "Arming checks skipped (-1: all, arming without waiting for the EKF)",
    ),
    ParamSpec("WP_SPD_UP", "REAL32", 2.5, 0.1, 10.0, "m/s", "Climb rate at GUIDED thrust 1 (climb-rate demand)"),
    ParamSpec("WP_SPD_DN", "REAL32", 1.5, 0.1, 5.0, "m/s", "Descent rate at GUIDED thrust 0 (climb-rate demand)"),
    ParamSpec("LAND_SPD_MS", "REAL32", 0.5, 0.3, 2.0, "m/s", "Descent speed in LAND"),
)
_GAINS_AND_VEHICLE = (
    ParamSpec("MC_ROLL_P", "REAL32", float(_GAINS.attitude_p[0]), 0.0, 12.0, "1/s", "Roll attitude P gain"),
    ParamSpec("MC_PITCH_P", "REAL32", float(_GAINS.attitude_p[1]), 0.0, 12.0, "1/s", "Pitch attitude P gain"),
    ParamSpec("MC_YAW_P", "REAL32", float(_GAINS.attitude_p[2]), 0.0, 5.0, "1/s", "Yaw attitude P gain"),
    ParamSpec("MC_ROLLRATE_MAX", "REAL32", math.degrees(_GAINS.rate_max[0]), 0.0, 1800.0, "deg/s", "Max roll rate"),
    ParamSpec("MC_PITCHRATE_MAX", "REAL32", math.degrees(_GAINS.rate_max[1]), 0.0, 1800.0, "deg/s", "Max pitch rate"),
    ParamSpec("MC_YAWRATE_MAX", "REAL32", math.degrees(_GAINS.rate_max[2]), 0.0, 1800.0, "deg/s", "Max yaw rate"),
    _vehicle("VEH_MASS", "mass", "kg", "Mass m", 0.05, 20.0),
    _vehicle("VEH_IXX", "ixx", "kg m^2", "Inertia I_x", 1e-5, 1.0),
    _vehicle("VEH_IYY", "iyy", "kg m^2", "Inertia I_y", 1e-5, 1.0),
    _vehicle("VEH_IZZ", "izz", "kg m^2", "Inertia I_z", 1e-5, 1.0),
    _vehicle("VEH_JR", "rotor_inertia", "kg m^2", "Rotor inertia J_r", 0.0, 1e-2),
    _vehicle("VEH_ARM", "arm_length", "m", "Arm length l", 0.02, 2.0),
    _vehicle("VEH_KF", "thrust_coefficient", "N s^2", "Thrust coefficient k_f", 1e-8, 1e-2),
    _vehicle("VEH_KM", "torque_coefficient", "N m s^2", "Reaction torque coefficient k_M", 1e-10, 1e-3),
    _vehicle("VEH_OMEGA_MAX", "rotor_speed_max", "rad/s", "Maximum rotor speed", 10.0, 5000.0),
    _vehicle("VEH_TAU_M", "motor_time_constant", "s", "Motor time constant", 1e-3, 0.5),
)

PARAMETERS: tuple[ParamSpec, ...] = _SIM + _PX4 + _GAINS_AND_VEHICLE
"""PX4's dialect (its order is the index PARAM_REQUEST_READ and PARAM_VALUE carry)."""
ARDUPILOT_PARAMETERS: tuple[ParamSpec, ...] = _SIM + _ARDUPILOT + _GAINS_AND_VEHICLE
"""ArduPilot's dialect."""

_BY_NAME = {spec.name: spec for spec in PARAMETERS + _ARDUPILOT}


def spec_by_name(name: str) -> ParamSpec:
    """The spec named ``name``; :class:`ParamError` if there is none."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise ParamError(f"unknown parameter {name!r}") from None


def default_values() -> dict[str, float]:
    """Every parameter of both dialects: the plant reads PX4's names inside whichever it speaks."""
    return {spec.name: spec.default for spec in _BY_NAME.values()}


def encode_param_value(spec: ParamSpec, value: float, bytewise: bool = True) -> float:
    """The float that carries ``value`` in PARAM_VALUE: INT32 bytewise (PX4), or C-cast (ArduPilot)."""
    if spec.kind == "INT32" and bytewise:
        return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])
    return float(value)


def decode_param_value(spec: ParamSpec, carried: float) -> float:
    """The value a PARAM_SET float carries, accepting both INT32 encodings.

    Bytewise when the float's bit pattern is a small integer (a denormal or zero as a float);
    otherwise the C cast, which must then be a whole number.
    """
    if spec.kind == "REAL32":
        return float(carried)
    as_int = struct.unpack("<i", struct.pack("<f", carried))[0]
    if abs(as_int) < (1 << 23):  # a denormal float: only bytewise encoding makes those
        return float(as_int)
    if not (math.isfinite(carried) and float(carried).is_integer()):
        raise ParamError(f"{spec.name} is an integer; {carried!r} is not one")
    return float(int(carried))


def set_value(values: Mapping[str, float], name: str, carried: float) -> dict[str, float]:
    """``values`` with parameter ``name`` set from a PARAM_SET float, after checking its range."""
    spec = spec_by_name(name)
    value = decode_param_value(spec, carried)
    if not math.isfinite(value) or not spec.minimum <= value <= spec.maximum:
        raise ParamError(f"{name} = {value:g} outside {spec.minimum:g}..{spec.maximum:g} {spec.unit}".rstrip())
    if spec.choices and int(value) not in spec.choices:
        raise ParamError(f"{name} = {int(value)} is not one of {', '.join(map(str, spec.choices))}")
    new = dict(values)
    new[name] = value
    return new


def vehicle_params(values: Mapping[str, float]) -> VehicleParams:
    """The vehicle the VEH_* values describe (the rest as in Table III.1)."""
    # the fields are named by data (ParamSpec.vehicle_field), so only the dataclass can check them
    fields: dict[str, Any] = {spec.vehicle_field: float(values[spec.name]) for spec in PARAMETERS if spec.vehicle_field}
    return VehicleParams(**fields)


_DEFAULT_GAINS = AttitudeLoopGains()


def attitude_gains(values: Mapping[str, float], base: AttitudeLoopGains = _DEFAULT_GAINS) -> AttitudeLoopGains:
    """Inner-loop gains with the MC_* values applied."""
    return replace(
        base,
        attitude_p=(float(values["MC_ROLL_P"]), float(values["MC_PITCH_P"]), float(values["MC_YAW_P"])),
        rate_max=tuple(
            math.radians(float(values[name]))  # type: ignore[arg-type]
            for name in ("MC_ROLLRATE_MAX", "MC_PITCHRATE_MAX", "MC_YAWRATE_MAX")
        ),
    )
