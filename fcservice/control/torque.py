"""From the attitude laws' Euler-angle commands to body torques the rotors can give.

Two pieces: the exact map from a law's U to the body torque (rigid body, nominal J), and the
limit of that torque at the commanded thrust (rotor speeds within their range).

The attitude laws see the thesis's subsystems φ̈ = F_φ + G_φ U_φ (II.25–II.27), which take the
Euler rates for the body rates. That is the rigid body only near level flight; at 1 rad of roll
and pitch at once (chapter III's steps) the body torque [l U_φ, l U_θ, U_ψ] moves the Euler
angles through a matrix that mixes the axes strongly, so a law's yaw command also rolls the
vehicle and the laws fight each other. Instead the command η̈_d = F + G ⊙ U the laws intend is
made the vehicle's Euler acceleration: with ω = W(η) η̇ and J ω̇ + ω × J ω = τ,

    τ = J (W η̈_d + Ẇ η̇) + ω × J ω  =  A U + c,   A = J W diag(G),  c = J (W F + Ẇ η̇) + ω × J ω.

Near level flight W ≈ I, Ẇ η̇ ≈ 0 and J F ≈ −ω × J ω, so τ ≈ [l U_φ, l U_θ, U_ψ], the thesis's
map; the two differ by terms of second order in the angles and rates.

A limit on the body torque is a limit on U only through A and c; `applied_command` gives the U
that a clipped torque delivers, so a law's anti-windup can hold exactly what the rotors give.

`feasible_torque` is that limit: roll and pitch within a box, and yaw — the axis with the
least authority, as in PX4's mixer — within what the rotors have left at the commanded thrust
once roll and pitch are served (II.15–II.16 with the rotor order of ``model.md``). No rotor
then clips, so the torque commanded is the torque the vehicle gets.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from fcservice.control.vehicle import NominalVehicle

__all__ = ["torque_map", "applied_command", "feasible_torque"]


@njit(cache=True)
def torque_map_row(
    ix: float,
    iy: float,
    iz: float,
    roll: float,
    pitch: float,
    droll: float,
    dpitch: float,
    dyaw: float,
    f0: float,
    f1: float,
    f2: float,
    g0: float,
    g1: float,
    g2: float,
    a: np.ndarray,
    c: np.ndarray,
) -> None:
    """A (3, 3) and c (3,) of one vehicle, written into `a` and `c`."""
    sr, sp, cr, cp = math.sin(roll), math.sin(pitch), math.cos(roll), math.cos(pitch)
    # ω = W(η) η̇ for ZYX angles (plant.frames.euler_rates_to_body_rates), and Ẇ
    w01, w02 = 0.0, -sp
    w11, w12 = cr, sr * cp
    w21, w22 = -sr, cr * cp
    wd02 = -cp * dpitch
    wd11, wd12 = -sr * droll, cr * cp * droll - sr * sp * dpitch
    wd21, wd22 = -cr * droll, -sr * cp * droll - cr * sp * dpitch
    p = droll + w01 * dpitch + w02 * dyaw
    q = w11 * dpitch + w12 * dyaw
    r = w21 * dpitch + w22 * dyaw
    # ω × J ω: (ω × Jω)_i = ω_j ω_k (J_k − J_j), (i, j, k) cyclic
    a[0, 0], a[0, 1], a[0, 2] = ix * g0, w01 * (ix * g1), w02 * (ix * g2)
    a[1, 0], a[1, 1], a[1, 2] = 0.0, w11 * (iy * g1), w12 * (iy * g2)
    a[2, 0], a[2, 1], a[2, 2] = 0.0, w21 * (iz * g1), w22 * (iz * g2)
    c[0] = ix * ((f0 + w01 * f1 + w02 * f2) + (wd02 * dyaw)) + q * r * (iz - iy)
    c[1] = iy * ((w11 * f1 + w12 * f2) + (wd11 * dpitch + wd12 * dyaw)) + r * p * (ix - iz)
    c[2] = iz * ((w21 * f1 + w22 * f2) + (wd21 * dpitch + wd22 * dyaw)) + p * q * (iy - ix)


@njit(cache=True)
def _torque_map_kernel(
    inertia: np.ndarray, euler: np.ndarray, rates: np.ndarray, f: np.ndarray, g: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    runs = euler.shape[0]
    a, c = np.empty((runs, 3, 3)), np.empty((runs, 3))
    for r in range(runs):
        torque_map_row(
            inertia[0],
            inertia[1],
            inertia[2],
            euler[r, 0],
            euler[r, 1],
            rates[r, 0],
            rates[r, 1],
            rates[r, 2],
            f[r, 0],
            f[r, 1],
            f[r, 2],
            g[r, 0],
            g[r, 1],
            g[r, 2],
            a[r],
            c[r],
        )
    return a, c


def _rows3(x: np.ndarray, lead: tuple[int, ...]) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.shape[:-1] != lead:
        x = np.broadcast_to(x, lead + (3,)).copy()
    return np.ascontiguousarray(x).reshape(-1, 3)


def torque_map(
    inertia: np.ndarray, euler: np.ndarray, euler_rates: np.ndarray, f: np.ndarray, g: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(A (..., 3, 3), c (..., 3)) of τ = A U + c for the attitude subsystems.

    inertia: [I_x, I_y, I_z]; euler (φ, θ, ψ) and euler_rates (..., 3); f, g: the nominal
    F and G of the roll, pitch and yaw subsystems (..., 3)."""
    arrays = [np.asarray(x, dtype=float) for x in (euler, euler_rates, f, g)]
    lead = np.broadcast_shapes(*(x.shape[:-1] for x in arrays))
    a, c = _torque_map_kernel(np.ascontiguousarray(inertia, dtype=float), *(_rows3(x, lead) for x in arrays))
    return a.reshape(lead + (3, 3)), c.reshape(lead + (3,))


@njit(cache=True)
def solve3(a: np.ndarray, b0: float, b1: float, b2: float) -> tuple[float, float, float]:
    """x of a x = b for one 3 × 3 `a`: Gaussian elimination with partial pivoting (LAPACK's
    gesv, unrolled)."""
    m = np.empty((3, 4))
    for i in range(3):
        for j in range(3):
            m[i, j] = a[i, j]
    m[0, 3], m[1, 3], m[2, 3] = b0, b1, b2
    for k in range(3):
        pivot = k
        for i in range(k + 1, 3):
            if abs(m[i, k]) > abs(m[pivot, k]):
                pivot = i
        if pivot != k:
            for j in range(4):
                m[k, j], m[pivot, j] = m[pivot, j], m[k, j]
        for i in range(k + 1, 3):
            factor = m[i, k] / m[k, k]
            for j in range(k + 1, 4):
                m[i, j] -= factor * m[k, j]
    x2 = m[2, 3] / m[2, 2]
    x1 = (m[1, 3] - m[1, 2] * x2) / m[1, 1]
    x0 = (m[0, 3] - m[0, 1] * x1 - m[0, 2] * x2) / m[0, 0]
    return x0, x1, x2


@njit(cache=True)
def _applied_command_kernel(a: np.ndarray, c: np.ndarray, torque: np.ndarray) -> np.ndarray:
    out = np.empty((c.shape[0], 3))
    for r in range(c.shape[0]):
        out[r, 0], out[r, 1], out[r, 2] = solve3(
            a[r], torque[r, 0] - c[r, 0], torque[r, 1] - c[r, 1], torque[r, 2] - c[r, 2]
        )
    return out


def applied_command(a: np.ndarray, c: np.ndarray, torque: np.ndarray) -> np.ndarray:
    """The U (..., 3) that gives `torque` through τ = A U + c."""
    a, c, torque = (np.asarray(x, dtype=float) for x in (a, c, torque))
    lead = np.broadcast_shapes(a.shape[:-2], c.shape[:-1], torque.shape[:-1])
    if a.shape[:-2] != lead:
        a = np.broadcast_to(a, lead + (3, 3)).copy()
    u = _applied_command_kernel(np.ascontiguousarray(a).reshape(-1, 3, 3), _rows3(c, lead), _rows3(torque, lead))
    return u.reshape(lead + (3,))


def rotor_parameters(vehicle: NominalVehicle) -> np.ndarray:
    """[k_f, k_m, arm, Ω²_min, Ω²_max]: what `feasible_row` reads of the vehicle."""
    return np.array([vehicle.k_f, vehicle.k_m, vehicle.arm, vehicle.rotor_speed_min**2, vehicle.rotor_speed_max**2])


@njit(cache=True)
def feasible_row(
    rotors: np.ndarray, box: np.ndarray, thrust: float, tx: float, ty: float, tz: float
) -> tuple[float, float, float]:
    """One torque limited to what the rotors give at `thrust`; `rotors` from `rotor_parameters`."""
    kf, km, arm, low, high = rotors[0], rotors[1], rotors[2], rotors[3], rotors[4]
    collective = thrust / (4.0 * kf)  # Ω² of every rotor with no torque
    margin = max(min(high - collective, collective - low), 0.0)
    roll_limit = min(box[0], (2.0 * kf * arm) * margin)
    pitch_limit = min(box[1], (2.0 * kf * arm) * margin)
    tx = min(max(tx, -roll_limit), roll_limit)
    ty = min(max(ty, -pitch_limit), pitch_limit)
    # Ω² each rotor pair moves by for roll (2, 4) and pitch (1, 3)
    roll, pitch = abs(tx) / (2.0 * kf * arm), abs(ty) / (2.0 * kf * arm)
    up = (4.0 * km) * max(min(high - collective - pitch, collective - roll - low), 0.0)
    down = (4.0 * km) * max(min(high - collective - roll, collective - pitch - low), 0.0)
    tz = min(max(tz, -min(box[2], down)), min(box[2], up))
    return tx, ty, tz


@njit(cache=True)
def _feasible_kernel(rotors: np.ndarray, box: np.ndarray, thrust: np.ndarray, torque: np.ndarray) -> np.ndarray:
    out = np.empty((torque.shape[0], 3))
    for r in range(torque.shape[0]):
        out[r, 0], out[r, 1], out[r, 2] = feasible_row(rotors, box, thrust[r], torque[r, 0], torque[r, 1], torque[r, 2])
    return out


def feasible_torque(vehicle: NominalVehicle, thrust: np.ndarray, torque: np.ndarray, box: np.ndarray) -> np.ndarray:
    """`torque` (..., 3) limited to what the rotors give at `thrust` (...,) [N] without clipping
    one: τ_x, τ_y first to ±box[:2] and to the rotor range with no yaw, then τ_z to ±box[2] and
    to the margin the rotors have left (rotors 1, 3 speed up for +τ_z, 2, 4 for −τ_z)."""
    thrust, torque = np.asarray(thrust, dtype=float), np.asarray(torque, dtype=float)
    lead = np.broadcast_shapes(thrust.shape, torque.shape[:-1])
    if thrust.shape != lead:
        thrust = np.broadcast_to(thrust, lead).copy()
    box = np.ascontiguousarray(np.broadcast_to(np.asarray(box, dtype=float), (3,)))
    limited = _feasible_kernel(
        rotor_parameters(vehicle),
        box.copy() if not box.flags.writeable else box,
        np.ascontiguousarray(thrust).reshape(-1),
        _rows3(torque, lead),
    )
    return limited.reshape(lead + (3,))
