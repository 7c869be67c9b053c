"""Virtual inputs and desired attitude (II.28-II.29 as corrected in `model.md`), thrust limits.

The x and y laws produce U_x, U_y [N]; with the z law's thrust U_z they fix the direction
of the thrust vector, i.e. the desired roll and pitch for a given yaw.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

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


def attitude_to_virtual_inputs(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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
    limit = np.asarray(_tilt_sine(tilt_max), dtype=float)
    arrays = [np.asarray(a, dtype=float) for a in (u_x, u_y, u_z, yaw, limit)]
    lead = np.broadcast_shapes(*(a.shape for a in arrays))
    rows = [np.ascontiguousarray(a if a.shape == lead else np.broadcast_to(a, lead).copy()).reshape(-1) for a in arrays]
    roll_d, pitch_d, clipped = _attitude_kernel(*rows)
    return roll_d.reshape(lead), pitch_d.reshape(lead), clipped.reshape(lead)


def _tilt_sine(tilt_max: float | np.ndarray) -> float | np.ndarray:
    """sin(tilt_max) for a limit checked to lie in (0, pi/2) rad (plain math for a scalar)."""
    if isinstance(tilt_max, (float, int)) and not isinstance(tilt_max, bool):
        if not 0.0 < tilt_max < math.pi / 2:  # also False for NaN
            raise TiltLimitError(f"tilt_max must be in (0, pi/2) rad, got {tilt_max!r}")
        return math.sin(tilt_max)
    tilt_max = np.asarray(tilt_max, dtype=float)
    if np.any(~np.isfinite(tilt_max)) or np.any(tilt_max <= 0.0) or np.any(tilt_max >= np.pi / 2):
        raise TiltLimitError(f"tilt_max must be in (0, pi/2) rad, got {tilt_max!r}")
    sine: np.ndarray = np.sin(tilt_max)
    return sine


@njit(cache=True)
def _clipped_ratio(numerator: float, denominator: float, valid: bool, limit: float) -> tuple[float, bool]:
    """numerator/denominator clipped to [-limit, limit], and whether it was clipped.

    Where `valid` is False (no positive thrust) the ratio is +-limit in the numerator's sign.
    The denominator is > 0, so the bounds are ordered."""
    if not valid:
        return math.copysign(limit, numerator) if numerator != 0.0 else 0.0, numerator != 0.0
    bound = limit * denominator
    # The outer clip only matters for subnormal thrust, where limit * denominator rounds.
    inside = min(max(min(max(numerator, -bound), bound) / denominator, -limit), limit)
    return inside, abs(numerator) > bound


@njit(cache=True)
def attitude_row(u_x: float, u_y: float, u_z: float, yaw: float, limit: float) -> tuple[float, float, bool]:
    """(φ_d, θ_d, clipped) of one vehicle (II.29); `limit` = sin(tilt_max)."""
    cy, sy = math.cos(yaw), math.sin(yaw)
    # Clip the numerators against limit*U_z before dividing: no overflow for tiny U_z.
    lateral = u_x * sy - u_y * cy  # U_z sin(phi_d)
    forward = u_x * cy + u_y * sy  # U_z cos(phi_d) sin(theta_d)
    positive = u_z > 0.0
    safe_uz = u_z if positive else 1.0
    roll_arg, roll_clipped = _clipped_ratio(lateral, safe_uz, positive, limit)
    roll_d = math.asin(roll_arg)
    pitch_arg, pitch_clipped = _clipped_ratio(forward, safe_uz * math.cos(roll_d), positive, limit)
    return roll_d, math.asin(pitch_arg), roll_clipped or pitch_clipped


@njit(cache=True)
def _attitude_kernel(
    u_x: np.ndarray, u_y: np.ndarray, u_z: np.ndarray, yaw: np.ndarray, limit: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    runs = u_x.shape[0]
    roll_d, pitch_d, clipped = np.empty(runs), np.empty(runs), np.empty(runs, dtype=np.bool_)
    for r in range(runs):
        roll_d[r], pitch_d[r], clipped[r] = attitude_row(u_x[r], u_y[r], u_z[r], yaw[r], limit[r])
    return roll_d, pitch_d, clipped


@njit(cache=True)
def clip_thrust_scalar(u_z: float, thrust_min: float, thrust_max: float) -> tuple[float, bool]:
    """One U_z clipped to [thrust_min, thrust_max], and whether the clip engaged."""
    clipped = min(max(u_z, thrust_min), thrust_max)
    return clipped, clipped != u_z


@njit(cache=True)
def _clip_thrust_kernel(u_z: np.ndarray, thrust_min: float, thrust_max: float) -> tuple[np.ndarray, np.ndarray]:
    value, clipped = np.empty(u_z.shape[0]), np.empty(u_z.shape[0], dtype=np.bool_)
    for r in range(u_z.shape[0]):
        value[r], clipped[r] = clip_thrust_scalar(u_z[r], thrust_min, thrust_max)
    return value, clipped


def clip_thrust(u_z: np.ndarray, vehicle: NominalVehicle) -> tuple[np.ndarray, np.ndarray]:
    """U_z clipped to [thrust_min, thrust_max] [N], and where the clip engaged."""
    u_z = np.asarray(u_z, dtype=float)
    value, clipped = _clip_thrust_kernel(np.ascontiguousarray(u_z).reshape(-1), vehicle.thrust_min, vehicle.thrust_max)
    return value.reshape(u_z.shape), clipped.reshape(u_z.shape)


def normalised_thrust(u_z: np.ndarray, vehicle: NominalVehicle) -> np.ndarray:
    """Normalised thrust U_z / thrust_max, as the autopilot interface takes it (0..1 when
    U_z has been clipped by `clip_thrust`)."""
    return np.asarray(u_z, dtype=float) / vehicle.thrust_max
