"""The cascade's numbers between the laws, as numba kernels over the runs (any leading batch axes,
flattened inside).

They are built from the per-vehicle row functions of ``plant.frames``, `subsystems`, `attitude`,
`command_filter` and `torque` — the same ones their public vectorised functions run:
`measured_kernel` (Euler angles and rates, nominal F and G) before the position laws,
`attitude_command_kernel` (thrust clip, II.29, command filter, yaw wrap, torque map or attitude
target) between the groups, `torque_kernel` and `commands_kernel` after them, and
`torque_bounds_kernel` for a law whose command the rotors limit. They write into arrays the
caller allocates (returning arrays from a kernel costs more than making them).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from fcservice.control.attitude import attitude_row, clip_thrust_scalar
from fcservice.control.command_filter import step_element
from fcservice.control.subsystems import nominal_row
from fcservice.control.torque import feasible_row, solve3, torque_map_row
from plant.frames import (
    body_rates_to_euler_rates_row,
    euler_rates_to_body_rates_row,
    euler_to_quat_row,
    quat_to_euler_row,
    wrap_angle_scalar,
)

__all__ = [
    "attitude_command_kernel",
    "commands_kernel",
    "measured_kernel",
    "torque_bounds_kernel",
    "torque_kernel",
]


@njit(cache=True)
def measured_kernel(
    quaternion: np.ndarray,
    body_rates: np.ndarray,
    position: np.ndarray,
    velocity: np.ndarray,
    model: np.ndarray,
    tilt_floor: float,
    signals: np.ndarray,
) -> None:
    """What the laws read of the measured state, into `signals` (8, ..., 3): x1, x2, F, G of
    (x, y, z), then x1 (Euler angles), x2 (Euler rates), F, G of (φ, θ, ψ) (II.25–II.27)."""
    quaternion, body_rates = quaternion.reshape(-1, 4), body_rates.reshape(-1, 3)
    position, velocity = position.reshape(-1, 3), velocity.reshape(-1, 3)
    out = signals.reshape(8, -1, 3)
    mass = model[0]
    for r in range(quaternion.shape[0]):
        roll, pitch, yaw = quat_to_euler_row(quaternion[r, 0], quaternion[r, 1], quaternion[r, 2], quaternion[r, 3])
        droll, dpitch, dyaw = body_rates_to_euler_rates_row(
            roll, pitch, body_rates[r, 0], body_rates[r, 1], body_rates[r, 2]
        )
        f0, f1, f2, f3, f4, f5, g0, g1, g2, g3, g4, g5 = nominal_row(model, roll, pitch, droll, dpitch, dyaw, 0.0)
        # G_z's cos φ cos θ bounded below: the z laws never divide by ~0 when far tilted
        g2 = max(g2 * mass, tilt_floor) / mass
        for i in range(3):
            out[0, r, i] = position[r, i]
            out[1, r, i] = velocity[r, i]
        out[2, r, 0], out[2, r, 1], out[2, r, 2] = f0, f1, f2
        out[3, r, 0], out[3, r, 1], out[3, r, 2] = g0, g1, g2
        out[4, r, 0], out[4, r, 1], out[4, r, 2] = roll, pitch, yaw
        out[5, r, 0], out[5, r, 1], out[5, r, 2] = droll, dpitch, dyaw
        out[6, r, 0], out[6, r, 1], out[6, r, 2] = f3, f4, f5
        out[7, r, 0], out[7, r, 1], out[7, r, 2] = g3, g4, g5


@njit(cache=True)
def attitude_command_kernel(
    u_position: np.ndarray,
    signals: np.ndarray,
    free_flight: bool,
    torque_output: bool,
    yaw: np.ndarray,
    yaw_rate: np.ndarray,
    yaw_acceleration: np.ndarray,
    rig_references: np.ndarray,
    filter_value: np.ndarray,
    filter_rate: np.ndarray,
    filter_coefficients: np.ndarray,
    dt: float,
    limits: np.ndarray,
    inertia: np.ndarray,
    thrust: np.ndarray,
    clips: np.ndarray,
    filter_out: np.ndarray,
    references: np.ndarray,
    a: np.ndarray,
    c: np.ndarray,
    quaternion: np.ndarray,
    body_rates: np.ndarray,
) -> None:
    """From U_x, U_y, U_z to the attitude laws' references: the thrust clip, II.29 with the tilt
    clip, the command filter on (φ_d, θ_d), ψ_d next to the measured yaw; then either the
    torque map (A, c) or the attitude target (quaternion, body-rate feed-forward).

    Writes thrust, clips (2, ...) = (thrust clipped, tilt clipped), filter_out (2, ..., 2) =
    the filter's new value and rate, references (4, ..., 3) = the laws' y_d, ẏ_d, ÿ_d and the
    attitude reference, and A, c (torque output) or quaternion, body rates (attitude output)."""
    u_position, yaw, yaw_rate, yaw_acceleration = (
        u_position.reshape(-1, 3),
        yaw.reshape(-1),
        yaw_rate.reshape(-1),
        yaw_acceleration.reshape(-1),
    )
    filter_value, filter_rate = filter_value.reshape(-1, 2), filter_rate.reshape(-1, 2)
    euler, euler_rates, f, g = (
        signals.reshape(8, -1, 3)[4],
        signals.reshape(8, -1, 3)[5],
        signals.reshape(8, -1, 3)[6],
        signals.reshape(8, -1, 3)[7],
    )
    thrust, clips, filter_out = thrust.reshape(-1), clips.reshape(2, -1), filter_out.reshape(2, -1, 2)
    references = references.reshape(4, -1, 3)
    a, c = a.reshape(-1, 3, 3), c.reshape(-1, 3)
    quaternion, body_rates = quaternion.reshape(-1, 4), body_rates.reshape(-1, 3)
    period = filter_coefficients.shape[0]  # the filter's parameters repeat over the runs
    for r in range(u_position.shape[0]):
        thrust[r], clips[0, r] = clip_thrust_scalar(u_position[r, 2], limits[0], limits[1])
        clips[1, r] = False
        if free_flight:
            roll_d, pitch_d, clips[1, r] = attitude_row(
                u_position[r, 0], u_position[r, 1], thrust[r], yaw[r % yaw.shape[0]], limits[2]
            )  # II.29
            for j, command in enumerate((roll_d, pitch_d)):
                value, rate, acceleration, _ = step_element(
                    filter_coefficients[(2 * r + j) % period], filter_value[r, j], filter_rate[r, j], command, dt
                )
                filter_out[0, r, j], filter_out[1, r, j] = value, rate
                references[0, r, j], references[1, r, j], references[2, r, j] = value, rate, acceleration
            references[0, r, 2] = yaw[r % yaw.shape[0]]
            references[1, r, 2] = yaw_rate[r % yaw_rate.shape[0]]
            references[2, r, 2] = yaw_acceleration[r % yaw_acceleration.shape[0]]
        else:
            for i in range(3):
                for j in range(3):
                    references[i, r, j] = rig_references[i, r, j]
        for j in range(3):
            references[3, r, j] = references[0, r, j]
        if torque_output:
            # e1 = ψ_d − ψ wrapped to (−π, π]: the law sees a reference next to the measured yaw
            references[0, r, 2] = euler[r, 2] + wrap_angle_scalar(references[0, r, 2] - euler[r, 2])
            torque_map_row(
                inertia[0],
                inertia[1],
                inertia[2],
                euler[r, 0],
                euler[r, 1],
                euler_rates[r, 0],
                euler_rates[r, 1],
                euler_rates[r, 2],
                f[r, 0],
                f[r, 1],
                f[r, 2],
                g[r, 0],
                g[r, 1],
                g[r, 2],
                a[r],
                c[r],
            )
        else:
            roll_d, pitch_d = references[3, r, 0], references[3, r, 1]
            yaw_d = wrap_angle_scalar(references[3, r, 2])
            references[3, r, 2] = yaw_d
            quaternion[r, 0], quaternion[r, 1], quaternion[r, 2], quaternion[r, 3] = euler_to_quat_row(
                roll_d, pitch_d, yaw_d
            )
            body_rates[r, 0], body_rates[r, 1], body_rates[r, 2] = euler_rates_to_body_rates_row(
                roll_d, pitch_d, references[1, r, 0], references[1, r, 1], references[1, r, 2]
            )


@njit(cache=True)
def _torque_wanted(a: np.ndarray, c: np.ndarray, u: np.ndarray, r: int) -> tuple[float, float, float]:
    """A U + c of run r."""
    return (
        a[r, 0, 0] * u[r, 0] + a[r, 0, 1] * u[r, 1] + a[r, 0, 2] * u[r, 2] + c[r, 0],
        a[r, 1, 0] * u[r, 0] + a[r, 1, 1] * u[r, 1] + a[r, 1, 2] * u[r, 2] + c[r, 1],
        a[r, 2, 0] * u[r, 0] + a[r, 2, 1] * u[r, 1] + a[r, 2, 2] * u[r, 2] + c[r, 2],
    )


@njit(cache=True)
def torque_bounds_kernel(
    a: np.ndarray,
    c: np.ndarray,
    u: np.ndarray,
    thrust: np.ndarray,
    rotors: np.ndarray,
    box: np.ndarray,
    bound: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
) -> bool:
    """Whether the torque A U + c is infeasible anywhere (`torque.feasible_torque`); if so,
    writes where the U the feasible torque delivers binds U (`bound`) and the bounds on U
    there (`lower`, `upper`; ∓inf elsewhere)."""
    a, c, u, thrust = a.reshape(-1, 3, 3), c.reshape(-1, 3), u.reshape(-1, 3), thrust.reshape(-1)
    bound, lower, upper = bound.reshape(-1, 3), lower.reshape(-1, 3), upper.reshape(-1, 3)
    runs = u.shape[0]
    limited = np.empty((runs, 3))
    infeasible = False
    for r in range(runs):
        t0, t1, t2 = _torque_wanted(a, c, u, r)
        limited[r, 0], limited[r, 1], limited[r, 2] = feasible_row(rotors, box, thrust[r], t0, t1, t2)
        infeasible = infeasible or limited[r, 0] != t0 or limited[r, 1] != t1 or limited[r, 2] != t2
    for r in range(runs):
        applied = (
            solve3(a[r], limited[r, 0] - c[r, 0], limited[r, 1] - c[r, 1], limited[r, 2] - c[r, 2])
            if infeasible
            else (u[r, 0], u[r, 1], u[r, 2])
        )
        for i in range(3):
            bound[r, i] = abs(applied[i] - u[r, i]) > 1e-9 * (1.0 + abs(u[r, i]))
            lower[r, i] = applied[i] if bound[r, i] and applied[i] > u[r, i] else -np.inf
            upper[r, i] = applied[i] if bound[r, i] and applied[i] < u[r, i] else np.inf
    return infeasible


@njit(cache=True)
def torque_kernel(
    a: np.ndarray,
    c: np.ndarray,
    u: np.ndarray,
    thrust: np.ndarray,
    limits_torque: bool,
    rotors: np.ndarray,
    box: np.ndarray,
    torque: np.ndarray,
    clipped: np.ndarray,
) -> None:
    """The body torque commanded, A U + c limited (`torque.feasible_torque` for a law with a
    command limit, else ±torque_max), and where a limit engaged: `clipped` comes in holding
    where the law's U was bound by the limit already."""
    a, c, u, thrust = a.reshape(-1, 3, 3), c.reshape(-1, 3), u.reshape(-1, 3), thrust.reshape(-1)
    torque, clipped = torque.reshape(-1, 3), clipped.reshape(-1, 3)
    for r in range(u.shape[0]):
        wanted = _torque_wanted(a, c, u, r)
        if limits_torque:
            torque[r, 0], torque[r, 1], torque[r, 2] = feasible_row(rotors, box, thrust[r], *wanted)
        else:
            for i in range(3):
                torque[r, i] = min(max(wanted[i], -box[i]), box[i])
        # the law's second step lands on the limit up to rounding: that is its bound, not a new clip
        for i in range(3):
            clipped[r, i] = clipped[r, i] or abs(torque[r, i] - wanted[i]) > 1e-9 * box[i]


@njit(cache=True)
def commands_kernel(
    u_position: np.ndarray,
    active_position: np.ndarray,
    norm_position: np.ndarray,
    u_attitude: np.ndarray,
    active_attitude: np.ndarray,
    norm_attitude: np.ndarray,
    out: np.ndarray,
) -> None:
    """The six U (AXES order) of both groups into `out` (3, ..., 6): commanded, adaptive norm,
    and the command minus the active law's own U (the switch offset)."""
    groups = (
        (u_position.reshape(-1, 3), active_position.reshape(-1, 3), norm_position.reshape(-1, 3)),
        (u_attitude.reshape(-1, 3), active_attitude.reshape(-1, 3), norm_attitude.reshape(-1, 3)),
    )
    out = out.reshape(3, -1, 6)
    for g in range(2):
        u, active, norm = groups[g]
        for r in range(out.shape[1]):
            for i in range(3):
                out[0, r, 3 * g + i] = u[r, i]
                out[1, r, 3 * g + i] = norm[r, i]
                out[2, r, 3 * g + i] = u[r, i] - active[r, i]
