"""The quadrotor's equations of motion and one physics step (`model.md`, "Dynamics").

Two models share one interface:

- ``newton-euler`` (default): state p (W), v (W), q (body→world), ω (B), Ω (rotor speeds) as a
  flat vector of 17 floats; II.2 and II.9 with z up, q̇ = ½ q ⊗ (0, ω), first-order motors
  (solved exactly under the held command; RK4 integrates the rigid body).
- ``thesis``: the state-space model II.25–II.27 as corrected in `model.md`: p, v, the Euler
  angles and their rates (taken as body rates), instantaneous rotors; 16 floats.

Why plain floats and lists here rather than numpy: the state is 17 numbers and numpy's per-call
overhead (~1 µs) is larger than the arithmetic, while a whole 60 s scenario is 60 000 steps.
The derivatives are therefore written out in scalar maths (the rotation entries inline the
quaternion → matrix formula of `plant.frames.quat_to_rotation`); everything that is not per
step goes through `plant.frames` and numpy.

What is constant over one step (zero-order hold) is a *conditions* row of floats, built by
`condition_rows` from the vehicle parameters actually in force and the external accelerations
and torques; the layout is `CONDITION_FIELDS`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial
from typing import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike

from plant.frames import euler_to_quat, quat_normalize, quat_to_euler
from plant.params import VehicleParams

__all__ = [
    "CONDITION_FIELDS",
    "MODELS",
    "Model",
    "condition_rows",
    "conditions",
    "newton_euler_derivative",
    "newton_euler_rk4",
    "rk4",
    "step",
    "thesis_derivative",
]

Vector = list[float]
Derivative = Callable[[Sequence[float], Sequence[float], Sequence[float]], Vector]

CONDITION_FIELDS = (
    "kf1", "kf2", "kf3", "kf4",   # η_i·k_f [N s²]: each rotor's thrust coefficient
    "km1", "km2", "km3", "km4",   # η_i·k_M [N m s²]: each rotor's reaction-torque coefficient
    "arm", "rotor_inertia", "ixx", "iyy", "izz",
    "inv_mass", "gravity", "drag_per_mass", "inv_tau",
    "ax", "ay", "az",             # external acceleration in W [m/s²]: p_xyz + F_wind/m
    "tx", "ty", "tz",             # external torque in B [N m]: J·p_φθψ + τ_wind
)


_INV_MASS = CONDITION_FIELDS.index("inv_mass")
_GRAVITY = CONDITION_FIELDS.index("gravity")
_AZ = CONDITION_FIELDS.index("az")
_INV_TAU = CONDITION_FIELDS.index("inv_tau")


def condition_rows(
    params: VehicleParams,
    *,
    mass_factor: ArrayLike = 1.0,
    inertia_factor: ArrayLike = (1.0, 1.0, 1.0),
    efficiency_factor: ArrayLike = (1.0, 1.0, 1.0, 1.0),
    linear_accel: ArrayLike = (0.0, 0.0, 0.0),
    angular_accel: ArrayLike = (0.0, 0.0, 0.0),
    force_world: ArrayLike = (0.0, 0.0, 0.0),
    torque_body: ArrayLike = (0.0, 0.0, 0.0),
) -> list[list[float]]:
    """Conditions rows (layout `CONDITION_FIELDS`), one per entry of the broadcast leading axis.

    The factors multiply the nominal `params` (a scenario's parameter changes). The additive
    disturbances p_i(t) enter as `model.md` says: F_dist,W = m·p_xyz and τ_dist,B = J·p_φθψ
    with the mass and inertia in force, so they are exactly accelerations in both models;
    wind is a force in W [N] and a torque in B [N m].
    """
    mass = params.mass * np.atleast_1d(np.asarray(mass_factor, dtype=float))[:, None]
    inertia = params.inertia * np.atleast_2d(np.asarray(inertia_factor, dtype=float))
    efficiency = np.asarray(params.rotor_efficiency) * np.atleast_2d(
        np.asarray(efficiency_factor, dtype=float))
    accel = np.atleast_2d(np.asarray(linear_accel, dtype=float)) + np.atleast_2d(
        np.asarray(force_world, dtype=float)) / mass
    torque = inertia * np.atleast_2d(np.asarray(angular_accel, dtype=float)) + np.atleast_2d(
        np.asarray(torque_body, dtype=float))
    columns = [
        params.thrust_coefficient * efficiency,
        params.torque_coefficient * efficiency,
        np.array([[params.arm_length, params.rotor_inertia]]),
        inertia,
        1.0 / mass,
        np.array([[params.gravity]]),
        params.drag_coefficient / mass,
        np.array([[1.0 / params.motor_time_constant]]),
        accel,
        torque,
    ]
    rows = max(len(column) for column in columns)
    table = np.concatenate([np.broadcast_to(column, (rows, column.shape[1])) for column in columns],
                           axis=1)
    return table.tolist()


def conditions(params: VehicleParams, **kwargs: ArrayLike) -> list[float]:
    """One conditions row; the keywords are those of `condition_rows`."""
    rows = condition_rows(params, **kwargs)
    if len(rows) != 1:
        raise ValueError(f"conditions() takes values for one step, got {len(rows)}")
    return rows[0]


def newton_euler_derivative(x: Sequence[float], rotors: Sequence[float],
                            c: Sequence[float]) -> Vector:
    """ẋ of the rigid body in the Newton–Euler model (II.2, II.9, II.17 with z up).

    `x` is the state without the rotor speeds (13 floats), `rotors` the rotor speeds Ω_i.
    """
    (_, _, _, vx, vy, vz, qw, qx, qy, qz, p, q, r) = x
    o1, o2, o3, o4 = rotors
    (kf1, kf2, kf3, kf4, km1, km2, km3, km4, arm, jr, ixx, iyy, izz,
     inv_m, g, drag, _, ax, ay, az, tx, ty, tz) = c
    s1, s2, s3, s4 = o1 * o1, o2 * o2, o3 * o3, o4 * o4
    f1, f2, f3, f4 = kf1 * s1, kf2 * s2, kf3 * s3, kf4 * s4
    thrust = (f1 + f2 + f3 + f4) * inv_m
    h_rotor = jr * (o2 + o4 - o1 - o3)   # J_r Ω_r along z_B
    return [
        vx, vy, vz,
        # R·[0, 0, U_z]/m: the third column of quat_to_rotation
        2.0 * (qx * qz + qw * qy) * thrust - drag * vx + ax,
        2.0 * (qy * qz - qw * qx) * thrust - drag * vy + ay,
        (1.0 - 2.0 * (qx * qx + qy * qy)) * thrust - g - drag * vz + az,
        -0.5 * (qx * p + qy * q + qz * r),
        0.5 * (qw * p + qy * r - qz * q),
        0.5 * (qw * q + qz * p - qx * r),
        0.5 * (qw * r + qx * q - qy * p),
        # J ω̇ = M_B − ω × Jω − ω × [0, 0, J_r Ω_r] + τ_ext   (II.2)
        ((iyy - izz) * q * r - h_rotor * q + arm * (f4 - f2) + tx) / ixx,
        ((izz - ixx) * r * p + h_rotor * p + arm * (f1 - f3) + ty) / iyy,
        ((ixx - iyy) * p * q + (km1 * s1 - km2 * s2 + km3 * s3 - km4 * s4) + tz) / izz,
    ]


def newton_euler_rk4(x: Sequence[float],
                     inputs: tuple[Sequence[float], Sequence[float], Sequence[float]],
                     c: Sequence[float], dt: float) -> Vector:
    """`rk4(newton_euler_derivative, x, inputs, c, dt)`, fused: the same numbers, bit for bit.

    The physics step runs 60 000 times per scenario and the generic form spends half its time
    building the intermediate state lists; here the conditions are unpacked once, the rotor
    terms are computed once per distinct rotor input (start, middle, end) and the stages run on
    local floats. `tests/plant/test_dynamics.py` holds the two forms equal.
    """
    (kf1, kf2, kf3, kf4, km1, km2, km3, km4, arm, jr, ixx, iyy, izz,
     inv_m, g, drag, _, ax, ay, az, tx, ty, tz) = c
    (px, py, pz, vx, vy, vz, qw, qx, qy, qz, p, q, r) = x
    rotor_terms = []
    for o1, o2, o3, o4 in inputs:
        s1, s2, s3, s4 = o1 * o1, o2 * o2, o3 * o3, o4 * o4
        f1, f2, f3, f4 = kf1 * s1, kf2 * s2, kf3 * s3, kf4 * s4
        rotor_terms.append(((f1 + f2 + f3 + f4) * inv_m, jr * (o2 + o4 - o1 - o3), arm * (f4 - f2),
                            arm * (f1 - f3), km1 * s1 - km2 * s2 + km3 * s3 - km4 * s4))
    start, middle, end = rotor_terms
    half = 0.5 * dt
    jyz, jzx, jxy = iyy - izz, izz - ixx, ixx - iyy
    svx, svy, svz, sqw, sqx, sqy, sqz, sp, sq, sr = vx, vy, vz, qw, qx, qy, qz, p, q, r
    stages = []
    for (thrust, h_rotor, mx, my, mz), advance in ((start, half), (middle, half), (middle, dt),
                                                   (end, None)):
        # the body of newton_euler_derivative on the stage values
        dvx = 2.0 * (sqx * sqz + sqw * sqy) * thrust - drag * svx + ax
        dvy = 2.0 * (sqy * sqz - sqw * sqx) * thrust - drag * svy + ay
        dvz = (1.0 - 2.0 * (sqx * sqx + sqy * sqy)) * thrust - g - drag * svz + az
        dqw = -0.5 * (sqx * sp + sqy * sq + sqz * sr)
        dqx = 0.5 * (sqw * sp + sqy * sr - sqz * sq)
        dqy = 0.5 * (sqw * sq + sqz * sp - sqx * sr)
        dqz = 0.5 * (sqw * sr + sqx * sq - sqy * sp)
        dp = (jyz * sq * sr - h_rotor * sq + mx + tx) / ixx
        dq = (jzx * sr * sp + h_rotor * sp + my + ty) / iyy
        dr = (jxy * sp * sq + mz + tz) / izz
        stages.append((svx, svy, svz, dvx, dvy, dvz, dqw, dqx, dqy, dqz, dp, dq, dr))
        if advance is None:   # the last stage: nothing more to advance to
            break
        svx, svy, svz = vx + advance * dvx, vy + advance * dvy, vz + advance * dvz
        sqw, sqx, sqy, sqz = qw + advance * dqw, qx + advance * dqx, qy + advance * dqy, qz + advance * dqz
        sp, sq, sr = p + advance * dp, q + advance * dq, r + advance * dr
    sixth = dt / 6.0
    k1, k2, k3, k4 = stages
    return [a + sixth * (b1 + 2.0 * (b2 + b3) + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]


def thesis_derivative(x: Sequence[float], rotors: Sequence[float], c: Sequence[float]) -> Vector:
    """ẋ of the thesis's state-space model (II.25–II.27 as corrected in `model.md`).

    Each subsystem is ẍ_i = F_i + G_i U_i + p_i; the Euler rates stand for the body rates.
    `x` is the state without the rotor speeds (12 floats), `rotors` the rotor speeds Ω_i.
    """
    (_, _, _, vx, vy, vz, phi, theta, psi, dphi, dtheta, dpsi) = x
    o1, o2, o3, o4 = rotors
    (kf1, kf2, kf3, kf4, km1, km2, km3, km4, arm, jr, ixx, iyy, izz,
     inv_m, g, drag, _, ax, ay, az, tx, ty, tz) = c
    s1, s2, s3, s4 = o1 * o1, o2 * o2, o3 * o3, o4 * o4
    f1, f2, f3, f4 = kf1 * s1, kf2 * s2, kf3 * s3, kf4 * s4
    thrust = (f1 + f2 + f3 + f4) * inv_m
    h_rotor = jr * (o2 + o4 - o1 - o3)
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    return [
        vx, vy, vz,
        thrust * (cphi * sth * cpsi + sphi * spsi) - drag * vx + ax,
        thrust * (cphi * sth * spsi - sphi * cpsi) - drag * vy + ay,
        thrust * cphi * cth - g - drag * vz + az,
        dphi, dtheta, dpsi,
        ((iyy - izz) * dtheta * dpsi - h_rotor * dtheta + arm * (f4 - f2) + tx) / ixx,
        ((izz - ixx) * dphi * dpsi + h_rotor * dphi + arm * (f1 - f3) + ty) / iyy,
        ((ixx - iyy) * dphi * dtheta + km1 * s1 - km2 * s2 + km3 * s3 - km4 * s4 + tz) / izz,
    ]


def rk4(derivative: Derivative, x: Sequence[float],
        inputs: tuple[Sequence[float], Sequence[float], Sequence[float]],
        c: Sequence[float], dt: float) -> Vector:
    """One classical Runge–Kutta step of ẋ = derivative(x, u(t), c).

    `inputs` is u at the start, the middle and the end of the step (the rotor speeds, which
    follow their own exactly solved dynamics); `c` is held.
    """
    start, middle, end = inputs
    half = 0.5 * dt
    k1 = derivative(x, start, c)
    k2 = derivative([a + half * b for a, b in zip(x, k1)], middle, c)
    k3 = derivative([a + half * b for a, b in zip(x, k2)], middle, c)
    k4 = derivative([a + dt * b for a, b in zip(x, k3)], end, c)
    sixth = dt / 6.0
    return [a + sixth * (b1 + 2.0 * (b2 + b3) + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]


# --- per-model attitude handling -------------------------------------------------------------

def _ne_finish(x: Vector) -> None:
    n = 1.0 / math.sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9])
    x[6] *= n
    x[7] *= n
    x[8] *= n
    x[9] *= n


def _ne_tilt_cosine(x: Sequence[float]) -> float:
    return 1.0 - 2.0 * (x[7] * x[7] + x[8] * x[8])


def _ne_level(x: Vector) -> None:
    qw, qx, qy, qz = x[6:10]
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    x[6:13] = [math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw), 0.0, 0.0, 0.0]


def _flat(position: ArrayLike, velocity: ArrayLike, attitude: ArrayLike, body_rates: ArrayLike,
          rotor_speeds: ArrayLike) -> Vector:
    parts = [np.asarray(v, dtype=float) for v in (position, velocity, body_rates, rotor_speeds)]
    if [p.shape for p in parts] != [(3,), (3,), (3,), (4,)]:
        raise ValueError("a state is position (3), velocity (3), quaternion (4), body rates (3) "
                         "and rotor speeds (4)")
    position, velocity, body_rates, rotor_speeds = parts
    return np.concatenate([position, velocity, attitude, body_rates, rotor_speeds]).tolist()


def _read_only(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False   # a state is shared by its readers; none may change it
    return a


def _ne_pack(position: ArrayLike, velocity: ArrayLike, quaternion: ArrayLike,
             body_rates: ArrayLike, rotor_speeds: ArrayLike) -> Vector:
    return _flat(position, velocity, quat_normalize(quaternion), body_rates, rotor_speeds)


def _ne_unpack(x: Sequence[float]) -> tuple[np.ndarray, ...]:
    a = _read_only(np.array(x))
    return a[0:3], a[3:6], a[6:10], a[10:13], a[13:17]


def _thesis_finish(x: Vector) -> None:
    return None


def _thesis_tilt_cosine(x: Sequence[float]) -> float:
    return math.cos(x[6]) * math.cos(x[7])


def _thesis_level(x: Vector) -> None:
    x[6] = x[7] = 0.0
    x[9] = x[10] = x[11] = 0.0


def _thesis_pack(position: ArrayLike, velocity: ArrayLike, quaternion: ArrayLike,
                 body_rates: ArrayLike, rotor_speeds: ArrayLike) -> Vector:
    euler = quat_to_euler(quat_normalize(quaternion))
    return _flat(position, velocity, euler, body_rates, rotor_speeds)


def _thesis_unpack(x: Sequence[float]) -> tuple[np.ndarray, ...]:
    a = _read_only(np.array(x))
    return a[0:3], a[3:6], _read_only(euler_to_quat(a[6:9])), a[9:12], a[12:16]


@dataclass(frozen=True)
class Model:
    """One dynamics model: its derivative and how its state vector holds the attitude.

    `pack` / `unpack` convert to and from (position, velocity, quaternion, body rates, rotor
    speeds); the thesis model reports its Euler rates as the body rates, as it assumes.
    `derivative` takes the state without the rotor speeds and the rotor speeds apart.
    """

    name: str
    rotor_index: int                          # the rotor speeds are the last four entries
    derivative: Derivative
    instantaneous_rotors: bool
    finish: Callable[[Vector], None]          # after each step (renormalise q)
    tilt_cosine: Callable[[Sequence[float]], float]   # R33: z_B·z_W
    level: Callable[[Vector], None]           # level attitude, same yaw, no rotation
    pack: Callable[..., Vector]
    unpack: Callable[[Sequence[float]], tuple[np.ndarray, ...]]
    integrate: Callable[..., Vector]          # (x, inputs, c, dt) → x: `rk4` of `derivative`


MODELS = {
    "newton-euler": Model("newton-euler", 13, newton_euler_derivative, False,
                          _ne_finish, _ne_tilt_cosine, _ne_level, _ne_pack, _ne_unpack,
                          newton_euler_rk4),
    "thesis": Model("thesis", 12, thesis_derivative, True,
                    _thesis_finish, _thesis_tilt_cosine, _thesis_level, _thesis_pack,
                    _thesis_unpack, partial(rk4, thesis_derivative)),
}


def step(model: Model, x: Sequence[float], landed: bool, cmd: Sequence[float],
         c: Sequence[float], dt: float, gimbal: bool = False) -> tuple[Vector, bool]:
    """One physics step: (state, landed) → (state, landed) under a held rotor command.

    `cmd` must already lie within the rotor limits (the simulator clips it). On the gimbal
    rig position and velocity stay where they are. Otherwise z = 0 is the ground: the vehicle
    cannot pass below it, and while the net vertical force does not lift it, it rests there
    level, at rest, without drifting (`model.md`, "Ground").
    """
    rotor = model.rotor_index
    if model.instantaneous_rotors:
        inputs = (cmd, cmd, cmd)
    else:
        # First-order motors under a held command, solved exactly: Ω(t) = u + (Ω0 − u)·e^(−t/τ)
        rate = dt * c[_INV_TAU]
        half, full = math.exp(-0.5 * rate), math.exp(-rate)
        start = x[rotor:]
        o1, o2, o3, o4 = start
        u1, u2, u3, u4 = cmd
        inputs = (start,
                  [u1 + (o1 - u1) * half, u2 + (o2 - u2) * half, u3 + (o3 - u3) * half, u4 + (o4 - u4) * half],
                  [u1 + (o1 - u1) * full, u2 + (o2 - u2) * full, u3 + (o3 - u3) * full, u4 + (o4 - u4) * full])
    new = model.integrate(x[:rotor], inputs, c, dt)
    new += inputs[2]
    model.finish(new)
    if gimbal:
        new[0:6] = x[0:6]
        return new, False
    if new[2] > 0.0:
        return new, False
    o1, o2, o3, o4 = inputs[2]
    lift = (c[0] * o1 * o1 + c[1] * o2 * o2 + c[2] * o3 * o3 + c[3] * o4 * o4) * c[_INV_MASS]
    if lift * model.tilt_cosine(new) + c[_AZ] > c[_GRAVITY]:
        new[2] = 0.0
        new[5] = max(new[5], 0.0)
        return new, False
    if landed:
        new[0:2] = x[0:2]
    new[2] = 0.0
    new[3] = new[4] = new[5] = 0.0
    model.level(new)
    return new, True
