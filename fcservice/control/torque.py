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

import numpy as np

from fcservice.control.vehicle import NominalVehicle

__all__ = ["torque_map", "applied_command", "feasible_torque"]

_NEXT, _AFTER = [1, 2, 0], [2, 0, 1]  # (ω × Jω)_i = ω_j ω_k (J_k − J_j), (i, j, k) cyclic


def torque_map(inertia: np.ndarray, euler: np.ndarray, euler_rates: np.ndarray,
               f: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(A (..., 3, 3), c (..., 3)) of τ = A U + c for the attitude subsystems.

    inertia: [I_x, I_y, I_z]; euler (φ, θ, ψ) and euler_rates (..., 3); f, g: the nominal
    F and G of the roll, pitch and yaw subsystems (..., 3)."""
    trig = np.empty((*euler.shape[:-1], 4))
    trig[..., :2], trig[..., 2:] = np.sin(euler[..., :2]), np.cos(euler[..., :2])
    sr, sp, cr, cp = trig[..., 0], trig[..., 1], trig[..., 2], trig[..., 3]
    droll, dpitch = euler_rates[..., 0], euler_rates[..., 1]
    # ω = W(η) η̇ for ZYX angles (plant.frames.euler_rates_to_body_rates), and Ẇ
    w = np.zeros((*euler.shape[:-1], 3, 3))
    w_dot = np.zeros_like(w)
    w[..., 0, 0] = 1.0
    w[..., 0, 2] = -sp
    w[..., 1, 1] = cr
    w[..., 1, 2] = sr * cp
    w[..., 2, 1] = -sr
    w[..., 2, 2] = cr * cp
    w_dot[..., 0, 2] = -cp * dpitch
    w_dot[..., 1, 1] = -sr * droll
    w_dot[..., 1, 2] = cr * cp * droll - sr * sp * dpitch
    w_dot[..., 2, 1] = -cr * droll
    w_dot[..., 2, 2] = -sr * cp * droll - cr * sp * dpitch
    rates = euler_rates[..., None]
    omega = (w @ rates)[..., 0]
    # ω × J ω; np.cross costs ten times this on 3-vectors
    gyroscopic = omega[..., _NEXT] * omega[..., _AFTER] * (inertia[_AFTER] - inertia[_NEXT])
    a = w * (inertia[:, None] * g[..., None, :])
    c = inertia * (w @ f[..., None] + w_dot @ rates)[..., 0] + gyroscopic
    return a, c


def applied_command(a: np.ndarray, c: np.ndarray, torque: np.ndarray) -> np.ndarray:
    """The U (..., 3) that gives `torque` through τ = A U + c."""
    return np.linalg.solve(a, (torque - c)[..., None])[..., 0]


def feasible_torque(vehicle: NominalVehicle, thrust: np.ndarray, torque: np.ndarray,
                    box: np.ndarray) -> np.ndarray:
    """`torque` (..., 3) limited to what the rotors give at `thrust` (...,) [N] without clipping
    one: τ_x, τ_y first to ±box[:2] and to the rotor range with no yaw, then τ_z to ±box[2] and
    to the margin the rotors have left (rotors 1, 3 speed up for +τ_z, 2, 4 for −τ_z)."""
    kf, km, arm = vehicle.k_f, vehicle.k_m, vehicle.arm
    low, high = vehicle.rotor_speed_min**2, vehicle.rotor_speed_max**2
    collective = np.asarray(thrust) / (4.0 * kf)  # Ω² of every rotor with no torque
    margin = np.maximum(np.minimum(high - collective, collective - low), 0.0)
    roll_pitch_limit = np.minimum(box[:2], (2.0 * kf * arm) * margin[..., None])
    limited = np.array(torque, dtype=float)
    limited[..., :2] = np.clip(limited[..., :2], -roll_pitch_limit, roll_pitch_limit)
    # Ω² each rotor pair moves by for roll (2, 4) and pitch (1, 3)
    roll, pitch = np.abs(limited[..., 0]) / (2.0 * kf * arm), np.abs(limited[..., 1]) / (2.0 * kf * arm)
    up = (4.0 * km) * np.maximum(np.minimum(high - collective - pitch, collective - roll - low), 0.0)
    down = (4.0 * km) * np.maximum(np.minimum(high - collective - roll, collective - pitch - low), 0.0)
    limited[..., 2] = np.clip(limited[..., 2], -np.minimum(box[2], down), np.minimum(box[2], up))
    return limited
