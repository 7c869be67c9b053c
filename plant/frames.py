"""Rotation maths and the one place where frames are converted.

Inside `plant` and `fcservice` everything is in the thesis's frames: world NWU (x north, y west,
z up), body FLU (x forward, y left, z up), Hamilton quaternions (w, x, y, z) mapping body to
world, ZYX Euler angles (roll φ, pitch θ, yaw ψ) with R = Rz(ψ)·Ry(θ)·Rx(φ) (II.23).
MAVLink speaks NED/FRD; the functions named `*_ned*` / `*_frd*` below are the only conversion
between the two, and both processes' MAVLink boundaries call them.

The boundary is a rotation by π about x (T = diag(1, −1, −1)) applied to both frames:
vectors change sign in y and z, R_NED←FRD = T·R·T, which for a quaternion flips the signs of
its y and z components, and Euler angles become (φ, −θ, −ψ).

Every function is vectorised over leading axes and allocates its result. They run every
control step on single vehicles, where a numpy call costs more than its arithmetic: components
are read as views (``q[..., 0]``) and results written into one `_columns` array rather than
through `np.moveaxis` and `np.stack`.
"""

from __future__ import annotations

import numpy as np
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


def quat_to_euler(q: ArrayLike) -> FloatArray:
    """ZYX Euler angles (…, 3) = (φ, θ, ψ) of a unit quaternion; θ is clipped at ±π/2."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.minimum(np.maximum(2 * (w * y - z * x), -1.0), 1.0))  # np.clip, cheaper
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return _columns(q.shape[:-1], roll, pitch, yaw)


def euler_to_quat(euler: ArrayLike) -> FloatArray:
    """Unit quaternion of ZYX Euler angles (…, 3) = (φ, θ, ψ): q = q_z(ψ) ⊗ q_y(θ) ⊗ q_x(φ)."""
    euler = np.asarray(euler, dtype=float)
    half = 0.5 * euler
    cos, sin = np.cos(half), np.sin(half)
    cr, cp, cy = cos[..., 0], cos[..., 1], cos[..., 2]
    sr, sp, sy = sin[..., 0], sin[..., 1], sin[..., 2]
    q = _columns(
        euler.shape[:-1],
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )
    return np.where(q[..., :1] < 0.0, -q, q)


def euler_rates_to_body_rates(euler: ArrayLike, euler_rates: ArrayLike) -> FloatArray:
    """Body rates (p, q, r) of ZYX Euler angle rates (φ̇, θ̇, ψ̇)."""
    euler = np.asarray(euler, dtype=float)
    rates = np.asarray(euler_rates, dtype=float)
    roll, pitch = euler[..., 0], euler[..., 1]
    droll, dpitch, dyaw = rates[..., 0], rates[..., 1], rates[..., 2]
    sr, cr = np.sin(roll), np.cos(roll)
    sp, cp = np.sin(pitch), np.cos(pitch)
    return _columns(
        np.broadcast_shapes(euler.shape, rates.shape)[:-1],
        droll - sp * dyaw,
        cr * dpitch + sr * cp * dyaw,
        -sr * dpitch + cr * cp * dyaw,
    )


def body_rates_to_euler_rates(euler: ArrayLike, body_rates: ArrayLike) -> FloatArray:
    """ZYX Euler angle rates of body rates; singular at θ = ±π/2 (gimbal lock)."""
    euler = np.asarray(euler, dtype=float)
    rates = np.asarray(body_rates, dtype=float)
    roll, pitch = euler[..., 0], euler[..., 1]
    p, q, r = rates[..., 0], rates[..., 1], rates[..., 2]
    sr, cr = np.sin(roll), np.cos(roll)
    cp, tp = np.cos(pitch), np.tan(pitch)
    return _columns(
        np.broadcast_shapes(euler.shape, rates.shape)[:-1],
        p + sr * tp * q + cr * tp * r,
        cr * q - sr * r,
        (sr * q + cr * r) / cp,
    )


def wrap_angle(angle: ArrayLike) -> FloatArray:
    """Angle wrapped to (−π, π]."""
    angle = np.asarray(angle, dtype=float)
    wrapped = np.mod(angle + np.pi, 2.0 * np.pi) - np.pi
    return np.where(wrapped == -np.pi, np.pi, wrapped)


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
