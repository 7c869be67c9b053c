"""The vehicle's physical parameters: Table III.1 of the thesis plus what it leaves out.

Every number the physics uses lives here, with its unit and where it comes from
(`model.md`, section "Parameters"); nothing in `plant.mixer` or `plant.dynamics` is a constant.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Sequence

import numpy as np

__all__ = ["VEHICLES", "ParameterError", "VehicleParams", "load_vehicle", "vehicle_names"]

#: The vehicle catalogue: one TOML file per airframe, its name the file's stem.
VEHICLES = Path(__file__).with_name("vehicles")


class ParameterError(ValueError):
    """A vehicle parameter outside its physical range."""


@dataclass(frozen=True)
class VehicleParams:
    """The quadrotor of Table III.1; SI units throughout."""

    mass: float = 0.65                    # m [kg], Table III.1
    gravity: float = 9.81                 # g [m/s²], Table III.1
    ixx: float = 7.5e-3                   # I_x [kg m²], Table III.1
    iyy: float = 7.5e-3                   # I_y [kg m²], Table III.1
    izz: float = 1.3e-2                   # I_z [kg m²], Table III.1
    rotor_inertia: float = 6.5e-5         # J_r [kg m²], Table III.1
    arm_length: float = 0.23              # l [m], Table III.1
    thrust_coefficient: float = 3.1e-5    # k_f (b) [N s²], Table III.1
    torque_coefficient: float = 7.5e-7    # k_M (d) [N m s²], Table III.1
    rotor_speed_max: float = 400.0        # Ω_max [rad/s], ours: thrust/weight ≈ 3.1
    idle_fraction: float = 0.1            # Ω_min = idle_fraction·Ω_max while armed, ours
    motor_time_constant: float = 0.02     # τ_m [s], first-order motor lag, ours
    drag_coefficient: float = 0.0         # c_d [N s/m], linear translational drag, ours (off)
    rotor_efficiency: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    # η_i [-]: rotor i's thrust and reaction torque are η_i·k_f Ω_i², η_i·k_M Ω_i² (actuator fault)

    def __post_init__(self) -> None:
        positive = ("mass", "gravity", "ixx", "iyy", "izz", "arm_length", "thrust_coefficient",
                    "torque_coefficient", "rotor_speed_max", "motor_time_constant")
        for spec in fields(self):
            value = getattr(self, spec.name)
            if spec.name == "rotor_efficiency":
                continue
            if not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise ParameterError(f"{spec.name} must be a finite number, got {value!r}")
            if spec.name in positive and value <= 0.0:
                raise ParameterError(f"{spec.name} must be positive, got {value}")
        if self.rotor_inertia < 0.0 or self.drag_coefficient < 0.0:
            raise ParameterError("rotor_inertia and drag_coefficient cannot be negative")
        if not 0.0 <= self.idle_fraction < 1.0:
            raise ParameterError(f"idle_fraction must be in [0, 1), got {self.idle_fraction}")
        efficiency = tuple(float(e) for e in self.rotor_efficiency)
        if len(efficiency) != 4 or not all(math.isfinite(e) and e >= 0.0 for e in efficiency):
            raise ParameterError(
                f"rotor_efficiency must be four finite factors ≥ 0, got {self.rotor_efficiency!r}")
        object.__setattr__(self, "rotor_efficiency", efficiency)

    @property
    def inertia(self) -> np.ndarray:
        """Diagonal of J (II.3) [kg m²]."""
        return np.array([self.ixx, self.iyy, self.izz])

    @property
    def weight(self) -> float:
        """m·g [N]."""
        return self.mass * self.gravity

    @property
    def hover_rotor_speed(self) -> float:
        """Ω at which four healthy rotors carry the weight: √(m g / 4 k_f) [rad/s]."""
        return math.sqrt(self.weight / (4.0 * self.thrust_coefficient))

    @property
    def idle_rotor_speed(self) -> float:
        """Ω_min while armed [rad/s] (disarmed it is 0)."""
        return self.idle_fraction * self.rotor_speed_max

    @property
    def thrust_max(self) -> float:
        """U_z,max = 4 k_f Ω_max² [N]."""
        return 4.0 * self.thrust_coefficient * self.rotor_speed_max**2

    @property
    def torque_max(self) -> np.ndarray:
        """Largest body torques [τx, τy, τz] [N m]: one rotor pair fully differential (II.17)."""
        f_max = self.thrust_coefficient * self.rotor_speed_max**2
        yaw = 2.0 * self.torque_coefficient * self.rotor_speed_max**2
        return np.array([self.arm_length * f_max, self.arm_length * f_max, yaw])

    def scaled(
        self,
        *,
        mass: float = 1.0,
        ixx: float = 1.0,
        iyy: float = 1.0,
        izz: float = 1.0,
        rotor_efficiency: Sequence[float] = (1.0, 1.0, 1.0, 1.0),
    ) -> "VehicleParams":
        """These parameters with mass, inertias and rotor efficiencies multiplied by factors.

        This is how a scenario's `ParameterChange`s act on the vehicle (`model.md`,
        "Disturbances and uncertainty").
        """
        factors = tuple(float(f) for f in rotor_efficiency)
        if len(factors) != 4:
            raise ParameterError(f"rotor_efficiency needs four factors, got {len(factors)}")
        return replace(
            self,
            mass=self.mass * mass,
            ixx=self.ixx * ixx,
            iyy=self.iyy * iyy,
            izz=self.izz * izz,
            rotor_efficiency=tuple(e * f for e, f in zip(self.rotor_efficiency, factors)),
        )


#: Keys of a vehicle file besides the `VehicleParams` fields (rotor_efficiency is a fault, not
#: the airframe's: scenarios change it).
_DESCRIPTION_KEYS = {"title", "source", "geometry"}
_GEOMETRIES = ("+",)  # rotors on the body axes: the only layout `plant.mixer` mixes
_REQUIRED = ("mass", "ixx", "iyy", "izz", "arm_length", "thrust_coefficient", "torque_coefficient",
             "rotor_speed_max")


def vehicle_names() -> list[str]:
    """The vehicle catalogue, sorted (``plant/vehicles/*.toml``)."""
    return sorted(path.stem for path in VEHICLES.glob("*.toml"))


def load_vehicle(name_or_path: str | Path) -> VehicleParams:
    """A vehicle by catalogue name (``crazyflie``) or path to a TOML file of `VehicleParams`
    fields (SI units; the file's comments give them). A wrong file raises ParameterError naming
    the file and the field."""
    path = Path(name_or_path)
    if path.suffix != ".toml":
        path = VEHICLES / f"{name_or_path}.toml"
        if not path.is_file():
            raise ParameterError(f"unknown vehicle {str(name_or_path)!r}; choose one of "
                                 f"{', '.join(vehicle_names())} or give a .toml path")
    try:
        with path.open("rb") as handle:
            data = tomllib.load(handle)
    except OSError as exc:
        raise ParameterError(f"{path}: cannot read the vehicle file: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{path}: not valid TOML: {exc}") from None
    allowed = {f.name for f in fields(VehicleParams)} - {"rotor_efficiency"}
    unknown = sorted(set(data) - allowed - _DESCRIPTION_KEYS)
    if unknown:
        raise ParameterError(f"{path}: unknown field {unknown[0]!r}; a vehicle has "
                             f"{', '.join(sorted(allowed | _DESCRIPTION_KEYS))}")
    missing = [name for name in _REQUIRED if name not in data]
    if missing:
        raise ParameterError(f"{path}: field {missing[0]!r} is missing")
    geometry = data.get("geometry", "+")
    if geometry not in _GEOMETRIES:
        raise ParameterError(f"{path}: field 'geometry' is {geometry!r}; the plant mixes "
                             f"{', '.join(repr(g) for g in _GEOMETRIES)} only")
    values = {}
    for name in sorted(set(data) & allowed):
        value = data[name]
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(f"{path}: field {name!r} must be a number, got {value!r}")
        values[name] = float(value)
    try:
        return VehicleParams(**values)
    except ParameterError as exc:
        raise ParameterError(f"{path}: {exc}") from None
