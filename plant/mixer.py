"""The rotor mixer: rotor speeds ↔ the thesis's control inputs U = [U_z, U_φ, U_θ, U_ψ].

Rotors sit at r1 = (−l, 0, 0), r2 = (0, −l, 0), r3 = (+l, 0, 0), r4 = (0, +l, 0) in FLU;
1 and 3 spin clockwise seen from above, 2 and 4 counter-clockwise (`model.md`, "Rotors and
mixer", which corrects the typos of II.13–II.16). Everything is vectorised over leading axes:
rotor speeds and U4 are arrays shaped (..., 4).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from plant.params import VehicleParams

__all__ = ["forces_to_rotor_speeds", "mix", "relative_rotor_speed", "rotor_speeds_to_forces"]

FloatArray = NDArray[np.float64]


def rotor_speeds_to_forces(omega: ArrayLike, params: VehicleParams) -> FloatArray:
    """U4 = [U_z, U_φ, U_θ, U_ψ] produced by rotor speeds Ω (..., 4) [rad/s] (II.13, corrected).

    Each rotor's thrust and reaction torque are scaled by its efficiency η_i, so with faulty
    `params` this gives what the damaged vehicle really produces.
    """
    omega = np.asarray(omega, dtype=float)
    squared = omega * omega * np.asarray(params.rotor_efficiency)
    s1, s2, s3, s4 = np.moveaxis(squared, -1, 0)
    kf, km = params.thrust_coefficient, params.torque_coefficient
    return np.stack(
        (kf * (s1 + s2 + s3 + s4), kf * (s4 - s2), kf * (s1 - s3), km * (s1 - s2 + s3 - s4)),
        axis=-1,
    )


def forces_to_rotor_speeds(
    u4: ArrayLike, params: VehicleParams, omega_min: float = 0.0
) -> tuple[FloatArray, np.ndarray]:
    """Rotor speeds (..., 4) that produce U4 = [U_z, U_φ, U_θ, U_ψ] (II.15–II.16, corrected).

    A negative Ω_i² becomes 0 (II.16's absolute value is not used: it would reverse a torque)
    and each Ω_i is clipped to [omega_min, Ω_max]. Returns (Ω, saturated) where `saturated`
    (shape (...)) is True wherever a rotor was clipped, so the U4 asked for is not what the
    rotors give. The allocation is that of a healthy vehicle: like a real flight controller it
    does not know the rotor efficiencies.
    """
    u4 = np.asarray(u4, dtype=float)
    if u4.shape[-1:] != (4,):
        raise ValueError(f"U4 must have 4 components [U_z, U_φ, U_θ, U_ψ], got shape {u4.shape}")
    if not 0.0 <= omega_min <= params.rotor_speed_max:
        raise ValueError(f"omega_min must be in [0, Ω_max={params.rotor_speed_max}], got {omega_min}")
    uz, uphi, utheta, upsi = np.moveaxis(u4, -1, 0)
    kf, km = params.thrust_coefficient, params.torque_coefficient
    collective = uz / (4.0 * kf)
    roll, pitch, yaw = uphi / (2.0 * kf), utheta / (2.0 * kf), upsi / (4.0 * km)
    squared = np.stack(
        (collective + pitch + yaw, collective - roll - yaw,
         collective - pitch + yaw, collective + roll - yaw),
        axis=-1,
    )
    omega = np.clip(np.sqrt(np.maximum(squared, 0.0)), omega_min, params.rotor_speed_max)
    # Signed speed asked for (negative for a negative Ω²); a tolerance keeps rounding at an
    # exact limit (e.g. Ω = Ω_max round-tripped) from counting as saturation.
    asked = np.sign(squared) * np.sqrt(np.abs(squared))
    tolerance = 1e-9 * params.rotor_speed_max
    saturated = np.any(
        (asked < omega_min - tolerance) | (asked > params.rotor_speed_max + tolerance), axis=-1)
    return omega, saturated


def mix(u4: Sequence[float], params: VehicleParams, omega_min: float = 0.0
        ) -> tuple[list[float], bool]:
    """`forces_to_rotor_speeds` for one U4: the simulator's per-step form (one kernel call).

    The autopilot mixes once per 1 ms physics step, where numpy's call overhead is ~20× the
    arithmetic; a test holds the two forms equal.
    """
    uz, uphi, utheta, upsi = u4
    omega = np.empty(4)
    saturated = mix_into(float(uz), float(uphi), float(utheta), float(upsi),
                         params.thrust_coefficient, params.torque_coefficient,
                         params.rotor_speed_max, float(omega_min), omega)
    return omega.tolist(), saturated


@njit(cache=True)
def mix_into(uz: float, uphi: float, utheta: float, upsi: float, kf: float, km: float,
             high: float, omega_min: float, omega: np.ndarray) -> bool:
    """`mix` for kernels: the rotor speeds into `omega` (4,), returns whether saturated."""
    tolerance = 1e-9 * high
    collective = uz / (4.0 * kf)
    roll, pitch, yaw = uphi / (2.0 * kf), utheta / (2.0 * kf), upsi / (4.0 * km)
    saturated = False
    for i in range(4):
        # II.15–II.16 (corrected)
        if i == 0:
            squared = collective + pitch + yaw
        elif i == 1:
            squared = collective - roll - yaw
        elif i == 2:
            squared = collective - pitch + yaw
        else:
            squared = collective + roll - yaw
        asked = math.sqrt(squared) if squared >= 0.0 else -math.sqrt(-squared)
        saturated = saturated or asked < omega_min - tolerance or asked > high + tolerance
        value = omega_min if omega_min > asked else asked   # Python's max/min, NaN included
        omega[i] = high if high < value else value
    return saturated


def relative_rotor_speed(omega: ArrayLike) -> FloatArray:
    """Ω_r = −Ω1 + Ω2 − Ω3 + Ω4 [rad/s], the rotors' net spin along +z_B (II.2)."""
    omega = np.asarray(omega, dtype=float)
    return -omega[..., 0] + omega[..., 1] - omega[..., 2] + omega[..., 3]
