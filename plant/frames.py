"""Rotation maths and the one place where frames are converted.

Inside `plant` and `fcservice` everything is in the thesis's frames: world NWU (x north, y west,
z up), body FLU (x forward, y left, z up), Hamilton quaternions (w, x, y, z) mapping body to
world, ZYX Euler angles (roll φ, pitch θ, yaw ψ) with R = Rz(ψ)·Ry(θ)·Rx(φ) (II.23).
MAVLink speaks NED/FRD; the functions named `*_ned*` / `*_frd*` below are the only conversion
between the two, and both processes' MAVLink boundaries call them.

The boundary is a rotation by π about x (T = diag(1, −1, −1)) applied to both frames:
vectors change sign in y and z, R_NED←FRD = T·R·T, which for a quaternion flips the signs of
its y and z components, and Euler angles become (φ, −θ, −ψ).

Every function is vectorised over leading axes and allocates its result. The ones the control
step runs (quaternion → Euler, Euler ↔ body rates, angle wrapping) are numba kernels over rows
of scalar code: on single vehicles a numpy call costs more than its arithmetic. Their per-row
functions (`quat_to_euler_row`, …) are what the controller's fused kernels call. The others
read components as views (``q[..., 0]``) and write results into one `_columns` array.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

_FLIP_YZ = np.array([1.0, -1.0, -1.0])
_FLIP_QUAT_YZ = np.array([1.0, 1.0, -1.0, -1.0])


def _columns(lead: tuple[int, ...], *columns: ArrayLike) -> FloatArray:
    """(*lead, len(columns)): the columns side by side on a new last axis (`np.stack`'s result)."""
    out = np.empty(lead + (len(columns),))
    for i, column in enumerate(columns):
        out[..., i] = column
    return out


# --- quaternions -----------------------------------------------------------------------------

def quat_multiply(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Hamilton product a ⊗ b of quaternions (w, x, y, z)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return _columns(
        np.broadcast_shapes(a.shape, b.shape)[:-1],
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quat_conjugate(q: ArrayLike) -> FloatArray:
    """The inverse rotation of a unit quaternion."""
    return np.asarray(q, dtype=float) * np.array([1.0, -1.0, -1.0, -1.0])


def quat_normalize(q: ArrayLike) -> FloatArray:
    """Scale to unit norm, with w ≥ 0 (q and −q are the same rotation)."""
    q = np.asarray(q, dtype=float)
    norm = np.sqrt((q * q).sum(axis=-1, keepdims=True))   # np.linalg.norm's own sum, cheaper
    if (norm == 0.0).any():
        raise ValueError("a zero quaternion has no rotation")
    q = q / norm
    return np.where(q[..., :1] < 0.0, -q, q)


def quat_to_rotation(q: ArrayLike) -> FloatArray:
    """Rotation matrix (…, 3, 3) of a unit quaternion; maps body vectors to world."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return _columns(
        q.shape[:-1],
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ).reshape(q.shape[:-1] + (3, 3))


def rotation_to_quat(r: ArrayLike) -> FloatArray:
    """Unit quaternion (w ≥ 0) of a rotation matrix, by Shepperd's method (stable for all R)."""
    r = np.asarray(r, dtype=float)
    m00, m11, m22 = r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]
    # Four candidate forms; each is well conditioned where its own component is largest.
    candidates = np.stack(
        (
            np.stack((1 + m00 + m11 + m22, r[..., 2, 1] - r[..., 1, 2],
                      r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]), axis=-1),
            np.stack((r[..., 2, 1] - r[..., 1, 2], 1 + m00 - m11 - m22,
                      r[..., 0, 1] + r[..., 1, 0], r[..., 0, 2] + r[..., 2, 0]), axis=-1),
            np.stack((r[..., 0, 2] - r[..., 2, 0], r[..., 0, 1] + r[..., 1, 0],
                      1 - m00 + m11 - m22, r[..., 1, 2] + r[..., 2, 1]), axis=-1),
            np.stack((r[..., 1, 0] - r[..., 0, 1], r[..., 0, 2] + r[..., 2, 0],
                      r[..., 1, 2] + r[..., 2, 1], 1 - m00 - m11 + m22), axis=-1),
        ),
        axis=-2,
    )
    best = np.argmax(np.stack((m00 + m11 + m22, m00, m11, m22), axis=-1), axis=-1)
    q = np.take_along_axis(candidates, best[..., None, None], axis=-2)[..., 0, :]
    return quat_normalize(q)


def _rows(a: ArrayLike, lead: tuple[int, ...], width: int) -> FloatArray:
    """`a` as C-contiguous float rows (-1, width) over the leading axes `lead` (a view when it
    already has that shape and layout: the common case; a copy when it must be broadcast)."""
    a = np.asarray(a, dtype=float)
    if a.shape[:-1] != lead:
        a = np.broadcast_to(a, lead + (width,)).copy()
    return np.ascontiguousarray(a).reshape(-1, width)


def _pair(a: ArrayLike, b: ArrayLike) -> tuple[tuple[int, ...], FloatArray, FloatArray]:
    """The common leading axes of two (…, 3) arrays and both as rows over them."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    lead = np.broadcast_shapes(a.shape[:-1], b.shape[:-1]) if a.shape != b.shape else a.shape[:-1]
    return lead, _rows(a, lead, 3), _rows(b, lead, 3)


@njit(cache=True)
def quat_to_euler_row(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """(φ, θ, ψ) of one unit quaternion; θ clipped at ±π/2."""
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(min(max(2.0 * (w * y - z * x), -1.0), 1.0))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


@njit(cache=True)
def _quat_to_euler_kernel(q: FloatArray) -> FloatArray:
    out = np.empty((q.shape[0], 3))
    for r in range(q.shape[0]):
        out[r, 0], out[r, 1], out[r, 2] = quat_to_euler_row(q[r, 0], q[r, 1], q[r, 2], q[r, 3])
    return out


def quat_to_euler(q: ArrayLike) -> FloatArray:
    """ZYX Euler angles (…, 3) = (φ, θ, ψ) of a unit quaternion; θ is clipped at ±π/2."""
    q = np.asarray(q, dtype=float)
    lead = q.shape[:-1]
    return _quat_to_euler_kernel(_rows(q, lead, 4)).reshape(lead + (3,))


@njit(cache=True)
def euler_to_quat_row(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(w, x, y, z), w ≥ 0, of one set of ZYX angles: q_z(ψ) ⊗ q_y(θ) ⊗ q_x(φ)."""
    cr, cp, cy = math.cos(0.5 * roll), math.cos(0.5 * pitch), math.cos(0.5 * yaw)
    sr, sp, sy = math.sin(0.5 * roll), math.sin(0.5 * pitch), math.sin(0.5 * yaw)
    w = cr * cp * cy + sr * sp * sy
    x = sr * cp * cy - cr * sp * sy
    y = cr * sp * cy + sr * cp * sy
    z = cr * cp * sy - sr * sp * cy
    if w < 0.0:
        return -w, -x, -y, -z
    return w, x, y, z


@njit(cache=True)
def _euler_to_quat_kernel(euler: FloatArray) -> FloatArray:
    out = np.empty((euler.shape[0], 4))
    for r in range(euler.shape[0]):
        out[r, 0], out[r, 1], out[r, 2], out[r, 3] = euler_to_quat_row(euler[r, 0], euler[r, 1], euler[r, 2])
    return out


def euler_to_quat(euler: ArrayLike) -> FloatArray:
    """Unit quaternion of ZYX Euler angles (…, 3) = (φ, θ, ψ): q = q_z(ψ) ⊗ q_y(θ) ⊗ q_x(φ)."""
    euler = np.asarray(euler, dtype=float)
    lead = euler.shape[:-1]
    return _euler_to_quat_kernel(_rows(euler, lead, 3)).reshape(lead + (4,))


@njit(cache=True)
def euler_rates_to_body_rates_row(roll: float, pitch: float, droll: float, dpitch: float,
                                  dyaw: float) -> tuple[float, float, float]:
    """(p, q, r) of one set of ZYX angles and their rates."""
    sr, cr = math.sin(roll), math.cos(roll)
    sp, cp = math.sin(pitch), math.cos(pitch)
    return droll - sp * dyaw, cr * dpitch + sr * cp * dyaw, -sr * dpitch + cr * cp * dyaw


@njit(cache=True)
def body_rates_to_euler_rates_row(roll: float, pitch: float, p: float, q: float,
                                  r: float) -> tuple[float, float, float]:
    """(φ̇, θ̇, ψ̇) of one set of ZYX angles and body rates."""
    sr, cr = math.sin(roll), math.cos(roll)
    cp, tp = math.cos(pitch), math.tan(pitch)
    return p + sr * tp * q + cr * tp * r, cr * q - sr * r, (sr * q + cr * r) / cp


@njit(cache=True)
def _rate_map_kernel(euler: FloatArray, rates: FloatArray, to_body: bool) -> FloatArray:
    out = np.empty((euler.shape[0], 3))
    for r in range(euler.shape[0]):
        roll, pitch = euler[r, 0], euler[r, 1]
        if to_body:
            out[r, 0], out[r, 1], out[r, 2] = euler_rates_to_body_rates_row(roll, pitch, rates[r, 0], rates[r, 1],
                                                                            rates[r, 2])
        else:
            out[r, 0], out[r, 1], out[r, 2] = body_rates_to_euler_rates_row(roll, pitch, rates[r, 0], rates[r, 1],
                                                                            rates[r, 2])
    return out


def euler_rates_to_body_rates(euler: ArrayLike, euler_rates: ArrayLike) -> FloatArray:
    """Body rates (p, q, r) of ZYX Euler angle rates (φ̇, θ̇, ψ̇)."""
    lead, euler, rates = _pair(euler, euler_rates)
    return _rate_map_kernel(euler, rates, True).reshape(lead + (3,))


def body_rates_to_euler_rates(euler: ArrayLike, body_rates: ArrayLike) -> FloatArray:
    """ZYX Euler angle rates of body rates; singular at θ = ±π/2 (gimbal lock)."""
    lead, euler, rates = _pair(euler, body_rates)
    return _rate_map_kernel(euler, rates, False).reshape(lead + (3,))


@njit(cache=True)
def wrap_angle_scalar(angle: float) -> float:
    """One angle wrapped to (−π, π] (Python's and numpy's float modulo: sign of the divisor)."""
    wrapped = (angle + math.pi) % (2.0 * math.pi) - math.pi
    return math.pi if wrapped == -math.pi else wrapped


@njit(cache=True)
def _wrap_angle_kernel(angles: FloatArray) -> FloatArray:
    out = np.empty(angles.shape[0])
    for r in range(angles.shape[0]):
        out[r] = wrap_angle_scalar(angles[r])
    return out


def wrap_angle(angle: ArrayLike) -> FloatArray:
    """Angle wrapped to (−π, π]."""
    angle = np.asarray(angle, dtype=float)
    return _wrap_angle_kernel(np.ascontiguousarray(angle).reshape(-1)).reshape(angle.shape)


# --- the MAVLink boundary --------------------------------------------------------------------

def nwu_to_ned(v: ArrayLike) -> FloatArray:
    """A world vector (position, velocity, force) from NWU to NED; its own inverse."""
    return np.asarray(v, dtype=float) * _FLIP_YZ


ned_to_nwu = nwu_to_ned


def flu_to_frd(v: ArrayLike) -> FloatArray:
    """A body vector (body rates, torque) from FLU to FRD; its own inverse."""
    return np.asarray(v, dtype=float) * _FLIP_YZ


frd_to_flu = flu_to_frd


def quat_nwu_flu_to_ned_frd(q: ArrayLike) -> FloatArray:
    """Body→world quaternion from (FLU→NWU) to (FRD→NED): T·R·T; its own inverse."""
    return np.asarray(q, dtype=float) * _FLIP_QUAT_YZ


quat_ned_frd_to_nwu_flu = quat_nwu_flu_to_ned_frd


def euler_nwu_to_ned(euler: ArrayLike) -> FloatArray:
    """ZYX Euler angles (φ, θ, ψ) in NWU/FLU to MAVLink's (roll, pitch, yaw) in NED/FRD."""
    return wrap_angle(np.asarray(euler, dtype=float) * _FLIP_YZ)


euler_ned_to_nwu = euler_nwu_to_ned


# --- scalar-last quaternions (scipy, ROS, rotorpy) -------------------------------------------

def quat_xyzw_to_wxyz(q: ArrayLike) -> FloatArray:
    """A quaternion (..., 4) from scalar-last (x, y, z, w) to this project's (w, x, y, z)."""
    return np.roll(np.asarray(q, dtype=float), 1, axis=-1)


def quat_wxyz_to_xyzw(q: ArrayLike) -> FloatArray:
    """A quaternion (..., 4) from (w, x, y, z) to scalar-last (x, y, z, w)."""
    return np.roll(np.asarray(q, dtype=float), -1, axis=-1)
