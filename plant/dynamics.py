"""The quadrotor's equations of motion and one physics step (`model.md`, "Dynamics").

Two models share one interface:

- ``newton-euler`` (default): state p (W), v (W), q (body→world), ω (B), Ω (rotor speeds) as a
  flat vector of 17 floats; II.2 and II.9 with z up, q̇ = ½ q ⊗ (0, ω), first-order motors
  (solved exactly under the held command; RK4 integrates the rigid body).
- ``thesis``: the state-space model II.25–II.27 as corrected in `model.md`: p, v, the Euler
  angles and their rates (taken as body rates), instantaneous rotors; 16 floats.

Why compiled scalar kernels (numba) rather than numpy: the state is 17 numbers and numpy's
per-call overhead (~1 µs) is larger than the arithmetic, while a whole 60 s scenario is 60 000
steps. One physics step is therefore one call of `step_kernel` (the derivatives written out in
scalar maths, the rotation entries inlining the quaternion → matrix formula of
`plant.frames.quat_to_rotation`), which the simulator and the autopilot core's fused control
period call directly on float arrays; the public functions below wrap the same kernels for
sequences of floats. Everything that is not per step goes through `plant.frames` and numpy.

What is constant over one step (zero-order hold) is a *conditions* row of floats, built by
`condition_rows` (or `condition_table`, as an array) from the vehicle parameters actually in force and the external accelerations
and torques; the layout is `CONDITION_FIELDS`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from numba import njit
from numpy.typing import ArrayLike

from plant.frames import euler_to_quat, quat_normalize, quat_to_euler
from plant.params import VehicleParams

__all__ = [
    "CONDITION_FIELDS",
    "MODELS",
    "Model",
    "condition_rows",
    "condition_table",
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


def condition_rows(params: VehicleParams, **kwargs: ArrayLike) -> list[list[float]]:
    """Conditions rows (layout `CONDITION_FIELDS`) as lists, one per entry of the broadcast
    leading axis; the keywords are those of `condition_table`, which gives them as an array."""
    return condition_table(params, **kwargs).tolist()


def condition_table(
    params: VehicleParams,
    *,
    mass_factor: ArrayLike = 1.0,
    inertia_factor: ArrayLike = (1.0, 1.0, 1.0),
    efficiency_factor: ArrayLike = (1.0, 1.0, 1.0, 1.0),
    linear_accel: ArrayLike = (0.0, 0.0, 0.0),
    angular_accel: ArrayLike = (0.0, 0.0, 0.0),
    force_world: ArrayLike = (0.0, 0.0, 0.0),
    torque_body: ArrayLike = (0.0, 0.0, 0.0),
) -> np.ndarray:
    """Conditions rows as an array (rows, len(CONDITION_FIELDS)), one per broadcast entry.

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
    return table


def conditions(params: VehicleParams, **kwargs: ArrayLike) -> list[float]:
    """One conditions row; the keywords are those of `condition_rows`."""
    rows = condition_rows(params, **kwargs)
    if len(rows) != 1:
        raise ValueError(f"conditions() takes values for one step, got {len(rows)}")
    return rows[0]


# --- kernels: the per-step arithmetic, compiled ------------------------------------------------
# The state is 17 numbers and a scenario is 60 000 steps: per-call overhead decides the cost, so
# one physics step is one kernel call. Conditions index by `CONDITION_FIELDS`; the expressions
# keep the order of operations of the scalar maths they replaced (no fastmath: bit for bit).

NEWTON_EULER, THESIS = 0, 1   # `step_kernel`'s model kinds


@njit(cache=True)
def _rotor_terms(o1: float, o2: float, o3: float, o4: float, c: np.ndarray
                 ) -> tuple[float, float, float, float, float]:
    """(U_z/m, J_r Ω_r, l(f4 − f2), l(f1 − f3), yaw reaction torque) of the rotor speeds."""
    s1, s2, s3, s4 = o1 * o1, o2 * o2, o3 * o3, o4 * o4
    f1, f2, f3, f4 = c[0] * s1, c[1] * s2, c[2] * s3, c[3] * s4
    return ((f1 + f2 + f3 + f4) * c[13], c[9] * (o2 + o4 - o1 - o3), c[8] * (f4 - f2),
            c[8] * (f1 - f3), c[4] * s1 - c[5] * s2 + c[6] * s3 - c[7] * s4)


@njit(cache=True, inline="always")
def _ne_derivative(x: np.ndarray, o: np.ndarray, c: np.ndarray, out: np.ndarray) -> None:
    thrust, h_rotor, mx, my, mz = _rotor_terms(o[0], o[1], o[2], o[3], c)
    vx, vy, vz = x[3], x[4], x[5]
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    p, q, r = x[10], x[11], x[12]
    ixx, iyy, izz, g, drag = c[10], c[11], c[12], c[14], c[15]
    out[0], out[1], out[2] = vx, vy, vz
    # R·[0, 0, U_z]/m: the third column of quat_to_rotation
    out[3] = 2.0 * (qx * qz + qw * qy) * thrust - drag * vx + c[17]
    out[4] = 2.0 * (qy * qz - qw * qx) * thrust - drag * vy + c[18]
    out[5] = (1.0 - 2.0 * (qx * qx + qy * qy)) * thrust - g - drag * vz + c[19]
    out[6] = -0.5 * (qx * p + qy * q + qz * r)
    out[7] = 0.5 * (qw * p + qy * r - qz * q)
    out[8] = 0.5 * (qw * q + qz * p - qx * r)
    out[9] = 0.5 * (qw * r + qx * q - qy * p)
    # J ω̇ = M_B − ω × Jω − ω × [0, 0, J_r Ω_r] + τ_ext   (II.2)
    out[10] = ((iyy - izz) * q * r - h_rotor * q + mx + c[20]) / ixx
    out[11] = ((izz - ixx) * r * p + h_rotor * p + my + c[21]) / iyy
    out[12] = ((ixx - iyy) * p * q + mz + c[22]) / izz


@njit(cache=True, inline="always")
def _thesis_derivative(x: np.ndarray, o: np.ndarray, c: np.ndarray, out: np.ndarray) -> None:
    thrust, h_rotor, mx, my, mz = _rotor_terms(o[0], o[1], o[2], o[3], c)
    phi, theta, psi, dphi, dtheta, dpsi = x[6], x[7], x[8], x[9], x[10], x[11]
    ixx, iyy, izz, g, drag = c[10], c[11], c[12], c[14], c[15]
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    out[0], out[1], out[2] = x[3], x[4], x[5]
    # II.25–II.27: ẍ_i = F_i + G_i U_i + p_i
    out[3] = thrust * (cphi * sth * cpsi + sphi * spsi) - drag * x[3] + c[17]
    out[4] = thrust * (cphi * sth * spsi - sphi * cpsi) - drag * x[4] + c[18]
    out[5] = thrust * cphi * cth - g - drag * x[5] + c[19]
    out[6], out[7], out[8] = dphi, dtheta, dpsi
    out[9] = ((iyy - izz) * dtheta * dpsi - h_rotor * dtheta + mx + c[20]) / ixx
    out[10] = ((izz - ixx) * dphi * dpsi + h_rotor * dphi + my + c[21]) / iyy
    o1, o2, o3, o4 = o[0], o[1], o[2], o[3]   # the yaw torque summed term by term, as II.27 reads
    out[11] = ((ixx - iyy) * dphi * dtheta + c[4] * (o1 * o1) - c[5] * (o2 * o2) + c[6] * (o3 * o3)
               - c[7] * (o4 * o4) + c[22]) / izz


# inlined into `_rk4` by numba with the two derivatives: as calls, their array arguments cost
# more than the arithmetic (measured: an RK4 step ~40 % dearer)
@njit(cache=True, inline="always")
def _derivative(kind: int, x: np.ndarray, o: np.ndarray, c: np.ndarray, out: np.ndarray) -> None:
    if kind == NEWTON_EULER:
        _ne_derivative(x, o, c, out)
    else:
        _thesis_derivative(x, o, c, out)


#: Rows of the workspace `step_kernel_into` takes, each as long as the state: the four RK4
#: slopes, the RK4 stage, and the rotor speeds at the middle (0..3) and end (4..7) of the step.
STEP_WORK_ROWS = 6


@njit(cache=True)
def _rk4(kind: int, x: np.ndarray, start: np.ndarray, middle: np.ndarray, end: np.ndarray,
         c: np.ndarray, dt: float, out: np.ndarray, work: np.ndarray) -> None:
    """Classical RK4 of the rigid body (x without the rotors) into `out`; `work` (≥ 5, ≥ n)
    holds the slopes and the stage (its contents do not matter: nothing is read before written).
    The slopes are taken as 1-D rows: indexing them as one 2-D array costs ~40 % more here."""
    n = x.shape[0]
    k1, k2, k3, k4, stage = work[0], work[1], work[2], work[3], work[4]
    half = 0.5 * dt
    _derivative(kind, x, start, c, k1)
    for i in range(n):
        stage[i] = x[i] + half * k1[i]
    _derivative(kind, stage, middle, c, k2)
    for i in range(n):
        stage[i] = x[i] + half * k2[i]
    _derivative(kind, stage, middle, c, k3)
    for i in range(n):
        stage[i] = x[i] + dt * k3[i]
    _derivative(kind, stage, end, c, k4)
    sixth = dt / 6.0
    for i in range(n):
        out[i] = x[i] + sixth * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])


@njit(cache=True)
def step_kernel(kind: int, x: np.ndarray, landed: bool, cmd: np.ndarray, c: np.ndarray,
                dt: float, gimbal: bool, new: np.ndarray) -> bool:
    """`step` into `new` (the next state); returns whether the vehicle now rests on the ground."""
    return step_kernel_into(kind, x, landed, cmd, c, dt, gimbal, new,
                            np.empty((STEP_WORK_ROWS, x.shape[0])))


@njit(cache=True)
def step_kernel_into(kind: int, x: np.ndarray, landed: bool, cmd: np.ndarray, c: np.ndarray,
                     dt: float, gimbal: bool, new: np.ndarray, work: np.ndarray) -> bool:
    """`step_kernel` with its workspace passed in (`STEP_WORK_ROWS` rows as long as `x`), so
    that a caller stepping many times allocates nothing per step."""
    rotor = x.shape[0] - 4
    middle, end = work[5, 0:4], work[5, 4:8]
    if kind == THESIS:   # instantaneous rotors
        for i in range(4):
            end[i] = cmd[i]
        _rk4(kind, x[:rotor], end, end, end, c, dt, new[:rotor], work)
    else:
        # First-order motors under a held command, solved exactly: Ω(t) = u + (Ω0 − u)·e^(−t/τ)
        rate = dt * c[_INV_TAU]
        half, full = math.exp(-0.5 * rate), math.exp(-rate)
        for i in range(4):
            middle[i] = cmd[i] + (x[rotor + i] - cmd[i]) * half
            end[i] = cmd[i] + (x[rotor + i] - cmd[i]) * full
        _rk4(kind, x[:rotor], x[rotor:], middle, end, c, dt, new[:rotor], work)
    for i in range(4):
        new[rotor + i] = end[i]
    if kind == NEWTON_EULER:
        norm = 1.0 / math.sqrt(new[6] * new[6] + new[7] * new[7] + new[8] * new[8] + new[9] * new[9])
        for i in range(6, 10):
            new[i] *= norm
    if gimbal:   # the rig holds position and velocity
        for i in range(6):
            new[i] = x[i]
        return False
    if new[2] > 0.0:
        return False
    # z = 0 is the ground (`model.md`, "Ground")
    lift = (c[0] * end[0] * end[0] + c[1] * end[1] * end[1] + c[2] * end[2] * end[2]
            + c[3] * end[3] * end[3]) * c[_INV_MASS]
    if kind == NEWTON_EULER:
        tilt_cosine = 1.0 - 2.0 * (new[7] * new[7] + new[8] * new[8])
    else:
        tilt_cosine = math.cos(new[6]) * math.cos(new[7])
    if lift * tilt_cosine + c[_AZ] > c[_GRAVITY]:
        new[2] = 0.0
        if 0.0 > new[5]:
            new[5] = 0.0
        return False
    if landed:
        new[0], new[1] = x[0], x[1]
    new[2] = new[3] = new[4] = new[5] = 0.0
    # level, same yaw, no rotation
    if kind == NEWTON_EULER:
        qw, qx, qy, qz = new[6], new[7], new[8], new[9]
        yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        new[6], new[7], new[8], new[9] = math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)
        new[10] = new[11] = new[12] = 0.0
    else:
        new[6] = new[7] = 0.0
        new[9] = new[10] = new[11] = 0.0
    return True


def _floats(values: Sequence[float]) -> np.ndarray:
    return np.ascontiguousarray(values, dtype=float)


def newton_euler_derivative(x: Sequence[float], rotors: Sequence[float],
                            c: Sequence[float]) -> Vector:
    """ẋ of the rigid body in the Newton–Euler model (II.2, II.9, II.17 with z up).

    `x` is the state without the rotor speeds (13 floats), `rotors` the rotor speeds Ω_i.
    """
    out = np.empty(13)
    _ne_derivative(_floats(x), _floats(rotors), _floats(c), out)
    return out.tolist()


def newton_euler_rk4(x: Sequence[float],
                     inputs: tuple[Sequence[float], Sequence[float], Sequence[float]],
                     c: Sequence[float], dt: float) -> Vector:
    """`rk4(newton_euler_derivative, x, inputs, c, dt)` as one kernel: the same numbers, bit for bit.

    `tests/plant/test_dynamics.py` holds the two forms equal.
    """
    return _kernel_rk4(NEWTON_EULER, 13, x, inputs, c, dt)


def thesis_derivative(x: Sequence[float], rotors: Sequence[float], c: Sequence[float]) -> Vector:
    """ẋ of the thesis's state-space model (II.25–II.27 as corrected in `model.md`).

    Each subsystem is ẍ_i = F_i + G_i U_i + p_i; the Euler rates stand for the body rates.
    `x` is the state without the rotor speeds (12 floats), `rotors` the rotor speeds Ω_i.
    """
    out = np.empty(12)
    _thesis_derivative(_floats(x), _floats(rotors), _floats(c), out)
    return out.tolist()


def _thesis_rk4(x: Sequence[float],
                inputs: tuple[Sequence[float], Sequence[float], Sequence[float]],
                c: Sequence[float], dt: float) -> Vector:
    return _kernel_rk4(THESIS, 12, x, inputs, c, dt)


def _kernel_rk4(kind: int, size: int, x: Sequence[float],
                inputs: tuple[Sequence[float], Sequence[float], Sequence[float]],
                c: Sequence[float], dt: float) -> Vector:
    """One RK4 step of model `kind` (`size` state floats) through the kernel, as a list."""
    out = np.empty(size)
    start, middle, end = (_floats(u) for u in inputs)
    _rk4(kind, _floats(x), start, middle, end, _floats(c), float(dt), out, np.empty((5, size)))
    return out.tolist()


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
    level: Callable[[Vector], None]           # level attitude, same yaw, no rotation
    pack: Callable[..., Vector]
    unpack: Callable[[Sequence[float]], tuple[np.ndarray, ...]]
    integrate: Callable[..., Vector]          # (x, inputs, c, dt) → x: `rk4` of `derivative`


MODELS = {
    "newton-euler": Model("newton-euler", 13, newton_euler_derivative, _ne_level, _ne_pack, _ne_unpack,
                          newton_euler_rk4),
    "thesis": Model("thesis", 12, thesis_derivative, _thesis_level, _thesis_pack, _thesis_unpack, _thesis_rk4),
}

_MODEL_KINDS = {"newton-euler": NEWTON_EULER, "thesis": THESIS}


def step(model: Model, x: Sequence[float], landed: bool, cmd: Sequence[float],
         c: Sequence[float], dt: float, gimbal: bool = False) -> tuple[Vector, bool]:
    """One physics step: (state, landed) → (state, landed) under a held rotor command.

    `cmd` must already lie within the rotor limits (the simulator clips it). On the gimbal
    rig position and velocity stay where they are. Otherwise z = 0 is the ground: the vehicle
    cannot pass below it, and while the net vertical force does not lift it, it rests there
    level, at rest, without drifting (`model.md`, "Ground").
    """
    new = np.empty(len(x))
    landed = step_kernel(_MODEL_KINDS[model.name], _floats(x), bool(landed), _floats(cmd),
                         _floats(c), float(dt), bool(gimbal), new)
    return new.tolist(), landed
