"""Virtual inputs and desired attitude (II.28-II.29 as corrected in `model.md`), thrust limits.

The x and y laws produce U_x, U_y [N]; with the z law's thrust U_z they fix the direction
of the thrust vector, i.e. the desired roll and pitch for a given yaw.
"""

from __future__ import annotations

import math

import numpy as np

from fcservice.control.vehicle import NominalVehicle

__all__ = [
    "TiltLimitError",
    "attitude_to_virtual_inputs",
    "clip_thrust",
    "normalised_thrust",
    "virtual_inputs_to_attitude",
]


class TiltLimitError(ValueError):
    """A tilt limit outside (0, pi/2) rad."""


def attitude_to_virtual_inputs(
    roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Forward map (II.28, corrected): mu_x = U_x/U_z, mu_y = U_y/U_z for a ZYX attitude.

    mu_x = c(phi) s(theta) c(psi) + s(phi) s(psi); mu_y = c(phi) s(theta) s(psi) - s(phi) c(psi):
    the x and y components of R e_z, the body z axis in the world frame.
    """
    roll, pitch, yaw = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (roll, pitch, yaw)))
    cr, sr = np.cos(roll), np.sin(roll)
    sp = np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    return cr * sp * cy + sr * sy, cr * sp * sy - sr * cy


def virtual_inputs_to_attitude(
    u_x: np.ndarray,
    u_y: np.ndarray,
    u_z: np.ndarray,
    yaw: np.ndarray,
    tilt_max: float | np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Desired roll and pitch from the virtual inputs (II.29, corrected), vectorised.

        phi_d   = arcsin( mu_x s(psi) - mu_y c(psi) )
        theta_d = arcsin( (mu_x c(psi) + mu_y s(psi)) / c(phi_d) ),   mu = U/U_z

    Each arcsin argument is clipped to [-sin(tilt_max), sin(tilt_max)]; `clipped` is True
    where either clip engaged (an argument strictly beyond the limit). U_z should already be
    clipped to the thrust limits (`clip_thrust`); where it is <= 0 the requested horizontal
    force cannot be met and the attitude saturates towards it (level if U_x = U_y = 0).
    Returns (roll_d, pitch_d, clipped) [rad, rad, bool].
    """
    limit = _tilt_sine(tilt_max)
    u_x, u_y, u_z, yaw = (np.asarray(a, dtype=float) for a in (u_x, u_y, u_z, yaw))
    cy, sy = np.cos(yaw), np.sin(yaw)
    # Clip the numerators against limit*U_z before dividing: no overflow for tiny U_z.
    # (The arithmetic broadcasts all four inputs: the outputs have their common shape.)
    lateral = u_x * sy - u_y * cy  # U_z sin(phi_d)
    forward = u_x * cy + u_y * sy  # U_z cos(phi_d) sin(theta_d)
    positive = u_z > 0.0
    safe_uz = np.where(positive, u_z, 1.0)

    roll_arg, roll_clipped = _clipped_ratio(lateral, safe_uz, positive, limit)
    roll_d = np.arcsin(roll_arg)
    pitch_arg, pitch_clipped = _clipped_ratio(forward, safe_uz * np.cos(roll_d), positive, limit)
    pitch_d = np.arcsin(pitch_arg)
    return roll_d, pitch_d, roll_clipped | pitch_clipped


def _tilt_sine(tilt_max: float | np.ndarray) -> float | np.ndarray:
    """sin(tilt_max) for a limit checked to lie in (0, pi/2) rad (plain math for a scalar)."""
    if isinstance(tilt_max, (float, int)) and not isinstance(tilt_max, bool):
        if not 0.0 < tilt_max < math.pi / 2:   # also False for NaN
            raise TiltLimitError(f"tilt_max must be in (0, pi/2) rad, got {tilt_max!r}")
        return math.sin(tilt_max)
    tilt_max = np.asarray(tilt_max, dtype=float)
    if np.any(~np.isfinite(tilt_max)) or np.any(tilt_max <= 0.0) or np.any(tilt_max >= np.pi / 2):
        raise TiltLimitError(f"tilt_max must be in (0, pi/2) rad, got {tilt_max!r}")
    return np.sin(tilt_max)


def _clipped_ratio(
    numerator: np.ndarray, denominator: np.ndarray, valid: np.ndarray, limit: float | np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """numerator/denominator clipped to [-limit, limit], and where it was clipped.

    Where `valid` is False (no positive thrust) the ratio is +-limit in the numerator's sign.
    The denominator is > 0, so the bounds are ordered and minimum/maximum are the clips
    (np.clip costs several times more on the few-element arrays of one vehicle).
    """
    bound = limit * denominator
    # The outer clip only matters for subnormal thrust, where limit * denominator rounds.
    inside = np.minimum(np.maximum(np.minimum(np.maximum(numerator, -bound), bound) / denominator, -limit), limit)
    clipped = np.abs(numerator) > bound
    if np.all(valid):
        return inside, clipped
    ratio = np.where(valid, inside, np.sign(numerator) * limit)
    return ratio, np.where(valid, clipped, numerator != 0.0)


def clip_thrust(u_z: np.ndarray, vehicle: NominalVehicle) -> tuple[np.ndarray, np.ndarray]:
    """U_z clipped to [thrust_min, thrust_max] [N], and where the clip engaged."""
    u_z = np.asarray(u_z, dtype=float)
    clipped_value = np.minimum(np.maximum(u_z, vehicle.thrust_min), vehicle.thrust_max)
    return clipped_value, clipped_value != u_z


def normalised_thrust(u_z: np.ndarray, vehicle: NominalVehicle) -> np.ndarray:
    """Normalised thrust U_z / thrust_max, as the autopilot interface takes it (0..1 when
    U_z has been clipped by `clip_thrust`)."""
    return np.asarray(u_z, dtype=float) / vehicle.thrust_max
