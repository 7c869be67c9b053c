"""What the control laws may assume about the vehicle: one nominal parameter object.

The laws never see the plant's true parameters; they use these nominal values (Table III.1 of
the thesis plus the limits `model.md` chooses). Units are SI throughout.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, fields

import numpy as np

__all__ = ["NominalVehicle", "VehicleParameterError"]


class VehicleParameterError(ValueError):
    """A nominal vehicle parameter that is not physically meaningful."""


@dataclass(frozen=True)
class NominalVehicle:
    """Nominal quadrotor parameters (Table III.1; rotor and tilt limits from `model.md`)."""

    mass: float = 0.65  # kg
    gravity: float = 9.81  # m/s^2
    ixx: float = 7.5e-3  # kg m^2
    iyy: float = 7.5e-3  # kg m^2
    izz: float = 1.3e-2  # kg m^2
    rotor_inertia: float = 6.5e-5  # kg m^2 (J_r)
    arm: float = 0.23  # m (l)
    k_f: float = 3.1e-5  # N s^2 (thrust coefficient b)
    k_m: float = 7.5e-7  # N m s^2 (drag-torque coefficient d)
    rotor_speed_max: float = 400.0  # rad/s
    rotor_speed_min: float = 40.0  # rad/s, armed idle = 0.1 * rotor_speed_max
    tilt_max: float = math.radians(35.0)  # rad, limit on each arcsin argument of II.29
    drag_coefficient: float = 0.0  # N s/m, linear translational drag −c·v (the thesis vehicle: none)

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool):
                raise VehicleParameterError(f"{f.name} must be a number, got {value!r}")
            if not isinstance(value, numbers.Real) or not math.isfinite(value):
                raise VehicleParameterError(f"{f.name} must be a finite number, got {value!r}")
        positive = ("mass", "gravity", "ixx", "iyy", "izz", "arm", "k_f", "k_m", "rotor_speed_max")
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise VehicleParameterError(f"{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("rotor_inertia", "drag_coefficient"):
            if getattr(self, name) < 0.0:
                raise VehicleParameterError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if not 0.0 <= self.rotor_speed_min < self.rotor_speed_max:
            raise VehicleParameterError(
                f"rotor_speed_min must be in [0, rotor_speed_max={self.rotor_speed_max}), "
                f"got {self.rotor_speed_min!r}"
            )
        if not 0.0 < self.tilt_max < math.pi / 2:
            raise VehicleParameterError(
                f"tilt_max must be in (0, pi/2) rad, got {self.tilt_max!r} "
                f"({math.degrees(self.tilt_max):.1f} deg)"
            )
        if self.hover_thrust >= self.thrust_max:
            raise VehicleParameterError(
                f"the vehicle cannot hover: weight {self.hover_thrust:.3f} N >= thrust_max "
                f"{self.thrust_max:.3f} N"
            )

    @property
    def inertia(self) -> np.ndarray:
        """Principal moments of inertia [I_x, I_y, I_z] [kg m^2]."""
        return np.array([self.ixx, self.iyy, self.izz])

    @property
    def thrust_max(self) -> float:
        """Largest total thrust U_z = 4 k_f Omega_max^2 [N] (II.13)."""
        return 4.0 * self.k_f * self.rotor_speed_max**2

    @property
    def thrust_min(self) -> float:
        """Smallest total thrust while armed, all rotors at idle: 4 k_f Omega_min^2 [N]."""
        return 4.0 * self.k_f * self.rotor_speed_min**2

    @property
    def torque_max(self) -> np.ndarray:
        """Largest body torques [l k_f W^2, l k_f W^2, 2 k_M W^2] with W = Omega_max [N m].

        One rotor pair at full speed and the other stopped (II.13, II.17).
        """
        w2 = self.rotor_speed_max**2
        return np.array([self.arm * self.k_f * w2, self.arm * self.k_f * w2, 2.0 * self.k_m * w2])

    @property
    def hover_thrust(self) -> float:
        """Thrust that balances the nominal weight, m g [N]."""
        return self.mass * self.gravity
