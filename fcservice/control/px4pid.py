"""PX4PID — PX4's multicopter position controller, as a law of this library.

The structure of PX4's ``PositionControl`` (``src/modules/mc_pos_control``, v1.14), on the
x, y, z subsystems together (world NWU, z up; PX4 works in NED, the signs are turned here):

    v_sp  = K_pos (p_d − p) + v_d             position P with the velocity feed-forward;
                                              horizontally within MPC_XY_VEL_MAX, the position
                                              part first (PX4's constrainXY), vertically within
                                              [−MPC_Z_VEL_MAX_DN, MPC_Z_VEL_MAX_UP]
    e_v   = v_sp − v
    a_sp  = a_d + (c/m) v_d + K_p e_v + I − K_d v̇_f
                                              velocity PID (MPC_*_VEL_{P,I,D}_ACC, in m/s²), the D
                                              term on the measured acceleration (a backward
                                              difference through a MPC_VELD_LP low-pass); |I_z| ≤ g;
                                              (c/m) v_d: the vehicle's linear drag at the reference
                                              velocity as feed-forward (not PX4: it has no drag
                                              model; 0 on a vehicle without drag, the thesis's)
    b_z   = (a_x, a_y, g)/‖·‖, tilt ≤ MPC_TILTMAX_AIR   the body z axis (horizontal and vertical
                                              acceleration decoupled, PX4's default)
    T     = max(m (a_z + g) / b_z,z, T_min)   collective thrust: the hover thrust m g produces g
    T_vec = T b_z, then saturated with vertical priority: |T_z| ≤ √(T_max² − min(|T_xy|, T_marg)²),
            |T_xy| ≤ √(T_max² − T_z²)                                (MPC_THR_XY_MARG)
    İ     = K_i e_v' with e_v,z' = 0 while T_z is at a limit in the direction of e_v,z, and
            e_v,xy' = e_v,xy − (2/K_p,xy)(a_sp,xy − a_xy,produced) while saturated
            (PX4's tracking anti-windup, Rundqwist 1990)

The output is the thrust vector as this library's virtual inputs: U_x, U_y = the horizontal
thrust [N], U_z = the collective thrust [N]; the cascade's II.29 turns U_x/U_z, U_y/U_z into
the same body z axis PX4's attitude setpoint has (its tilt clip, at the vehicle's tilt_max, only
engages when that is below MPC_TILTMAX_AIR).

Thrust in PX4 is normalised to the vehicle's maximum; here in newtons from the nominal vehicle
the preset was made for (``hover_thrust`` = m g / T_max, MPC_THR_HOVER; T_min, T_max, T_marg in
the same normalised units, MPC_THR_MIN/MAX/XY_MARG) — while the mass and gravity come from the
inputs' nominal model each step (G_x = 1/m, F_z = −g), so the hover thrust in newtons is always
the vehicle's.

Torque output (φ, θ, ψ): PX4's attitude P → body-rate PID, i.e. this library's ``pid`` law on
those three subsystems (``fcservice.control.pid``: MC_*_P, MC_*RATE_{P,I,D} scaled by τ_max/I)
with the gains in this law's φ, θ, ψ entries. In attitude output only the position part runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numba import njit

from fcservice.control import pid
from fcservice.control.kernel_arrays import flats, gain_layout, gain_stack, input_flats, output
from fcservice.control.laws import GainError
from fcservice.control.subsystems import AXES, SubsystemInputs
from fcservice.control.types import LawDiagnostics, _readable_repr, trusted_record
from fcservice.control.vehicle import NominalVehicle

__all__ = ["Gains", "State", "Px4PidDiagnostics", "initial_state", "step", "torque_limit"]

#: The AXES positions of the subsystems the vector position controller runs on.
_POSITION_AXES = (0, 1, 2)

#: The per-axis gains of the position kernel (x, y, z rows), by name (``kernel_arrays.gain_layout``).
_GAINS = gain_layout("k_outer", "k_p", "k_i", "k_d", "d_time_constant")

#: PX4 v1.14 defaults (``mc_pos_control_params.c``, ``mc_att_control_params.c``).
MPC_XY_P, MPC_XY_VEL_P_ACC, MPC_XY_VEL_I_ACC, MPC_XY_VEL_D_ACC = 0.95, 1.8, 0.4, 0.2
MPC_Z_P, MPC_Z_VEL_P_ACC, MPC_Z_VEL_I_ACC, MPC_Z_VEL_D_ACC = 1.0, 4.0, 2.0, 0.0
MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP, MPC_Z_VEL_MAX_DN = 12.0, 3.0, 1.5
MPC_TILTMAX_AIR = math.radians(45.0)
MPC_THR_MIN, MPC_THR_MAX, MPC_THR_XY_MARG, MPC_THR_HOVER = 0.12, 1.0, 0.3, 0.5
MPC_VELD_LP = 5.0  # Hz


@dataclass(frozen=True, eq=False, repr=False)
class Gains(pid.Gains):
    """``pid.Gains``' per-subsystem arrays (n,) in AXES order — on x, y, z: k_outer = MPC_*_P
    [1/s], k_p, k_i, k_d = MPC_*_VEL_{P,I,D}_ACC, inner_limit = MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP
    [m/s], d_cutoff_hz = MPC_VELD_LP (integral_limit, output_limit unused there: PX4 bounds the
    integrator by its anti-windup and |I_z| by g); on φ, θ, ψ: the ``pid`` law's attitude cascade —
    plus PX4's scalars:

    velocity_max_down [m/s] (MPC_Z_VEL_MAX_DN), tilt_max [rad] (MPC_TILTMAX_AIR), hover_thrust,
    thrust_min, thrust_max, thrust_xy_margin (MPC_THR_HOVER/MIN/MAX/XY_MARG, normalised to the
    vehicle's maximum thrust), drag_per_mass [1/s]: c/m of the vehicle's linear drag, whose
    value at the reference velocity is fed forward (not PX4's). axis_index: the AXES positions
    these gains are for (``select`` cuts it with the arrays); x, y, z must be all there or all
    absent.
    """

    velocity_max_down: float = MPC_Z_VEL_MAX_DN
    tilt_max: float = MPC_TILTMAX_AIR
    hover_thrust: float = 0.5
    thrust_min: float = MPC_THR_MIN
    thrust_max: float = MPC_THR_MAX
    thrust_xy_margin: float = MPC_THR_XY_MARG
    drag_per_mass: float = 0.0
    axis_index: np.ndarray = field(default_factory=lambda: np.arange(len(AXES)))

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in (
            "velocity_max_down",
            "tilt_max",
            "hover_thrust",
            "thrust_min",
            "thrust_max",
            "thrust_xy_margin",
            "drag_per_mass",
        ):
            value = float(getattr(self, name))
            if not math.isfinite(value) or value < 0.0:
                raise GainError(f"gain {name} must be a finite number >= 0, got {value!r}")
            object.__setattr__(self, name, value)
        if not 0.0 < self.tilt_max < math.pi / 2:
            raise GainError(f"gain tilt_max must be in (0, pi/2) rad, got {self.tilt_max!r}")
        if not self.thrust_min < self.hover_thrust < self.thrust_max:
            raise GainError(
                f"PX4PID needs thrust_min < hover_thrust < thrust_max, got {self.thrust_min}, "
                f"{self.hover_thrust}, {self.thrust_max}"
            )
        axis_index = np.array(self.axis_index, dtype=np.int64)
        axis_index.setflags(write=False)
        object.__setattr__(self, "axis_index", axis_index)
        present = np.isin(_POSITION_AXES, axis_index)
        if present.any() and not present.all():
            raise GainError("PX4PID runs x, y, z together: select all three or none")

    @property
    def has_position(self) -> bool:
        """Whether these gains include x, y, z (the vector position controller)."""
        return bool(np.isin(_POSITION_AXES, self.axis_index).all())

    @cached_property
    def position_rows(self) -> np.ndarray:
        """The position kernel's gains (3, count), x, y, z rows in ``_GAINS``' layout."""
        at = [int(np.flatnonzero(self.axis_index == i)[0]) for i in _POSITION_AXES]
        return gain_stack(
            _GAINS,
            k_outer=self.k_outer[at],
            k_p=self.k_p[at],
            k_i=self.k_i[at],
            k_d=self.k_d[at],
            d_time_constant=self.d_time_constant[at],
        )

    @cached_property
    def position_limits(self) -> np.ndarray:
        """[xy speed, up speed, down speed, tilt limit, hover, T_min, T_max, T_marg, c/m] (thrusts
        normalised), what the kernel reads besides the per-axis gains."""
        at = [int(np.flatnonzero(self.axis_index == i)[0]) for i in _POSITION_AXES]
        return np.array(
            [
                self.inner_limit[at[0]],
                self.inner_limit[at[2]],
                self.velocity_max_down,
                self.tilt_max,
                self.hover_thrust,
                self.thrust_min,
                self.thrust_max,
                self.thrust_xy_margin,
                self.drag_per_mass,
            ]
        )

    @cached_property
    def attitude_gains(self) -> pid.Gains | None:
        """``pid.Gains`` of the entries other than x, y, z (None: there are none), made once."""
        others = np.flatnonzero(~np.isin(self.axis_index, _POSITION_AXES))
        if others.size == 0:
            return None
        return pid.Gains(
            k_outer=self.k_outer[others],
            inner_limit=self.inner_limit[others],
            k_p=self.k_p[others],
            k_i=self.k_i[others],
            k_d=self.k_d[others],
            integral_limit=self.integral_limit[others],
            output_limit=self.output_limit[others],
            d_cutoff_hz=self.d_cutoff_hz[others],
        )

    @classmethod
    def thesis(cls, vehicle: NominalVehicle | None = None) -> Gains:
        """PX4's defaults: MPC_XY_P 0.95, MPC_XY_VEL_P/I/D_ACC 1.8/0.4/0.2, MPC_Z_P 1,
        MPC_Z_VEL_P/I/D_ACC 4/2/0, MPC_XY_VEL_MAX 12, MPC_Z_VEL_MAX_UP/DN 3/1.5 m/s,
        MPC_VELD_LP 5 Hz, MPC_TILTMAX_AIR 45°, MPC_THR_MAX/XY_MARG 1/0.3, the hover thrust
        m g / T_max of `vehicle` (the thesis vehicle by default) and MPC_THR_MIN at 0.12/0.5 of
        it; φ, θ, ψ: ``pid``'s thesis preset (PX4's MC_* defaults, scaled to that vehicle)."""
        return cls._px4(
            position=(
                [MPC_XY_P, MPC_Z_P],
                [MPC_XY_VEL_P_ACC, MPC_Z_VEL_P_ACC],
                [MPC_XY_VEL_I_ACC, MPC_Z_VEL_I_ACC],
                [MPC_XY_VEL_D_ACC, MPC_Z_VEL_D_ACC],
            ),
            attitude=pid.Gains.thesis(vehicle),
            vehicle=vehicle,
        )

    @classmethod
    def tuned(cls, vehicle: NominalVehicle | None = None) -> Gains:
        """Ours: PX4's structure and limits as in `thesis`, with the position and velocity gains
        and the attitude cascade of ``pid``'s tuned preset (what PX4's defaults become when
        tuned up for this small airframe, ``docs/tuning.md``, PID)."""
        tuned = pid.Gains.tuned(vehicle)
        return cls._px4(
            position=tuple(
                [float(getattr(tuned, name)[0]), float(getattr(tuned, name)[2])]
                for name in ("k_outer", "k_p", "k_i", "k_d")
            ),
            attitude=tuned,
            vehicle=vehicle,
        )

    @classmethod
    def _px4(cls, position: tuple[list[float], ...], attitude: pid.Gains, vehicle: NominalVehicle | None) -> Gains:
        """Gains from the (xy, z) pairs of position P and velocity P, I, D and the φ, θ, ψ
        entries of a ``pid`` preset, PX4's limits, the hover thrust of `vehicle`."""
        vehicle = vehicle if vehicle is not None else NominalVehicle()

        def axes(xy_z: list[float], attitude_values: np.ndarray) -> np.ndarray:
            return np.concatenate([[xy_z[0], xy_z[0], xy_z[1]], attitude_values[3:]])

        k_outer, k_p, k_i, k_d = position
        gravity = [vehicle.gravity, vehicle.gravity]
        return cls(
            k_outer=axes(k_outer, attitude.k_outer),
            inner_limit=axes([MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP], attitude.inner_limit),
            k_p=axes(k_p, attitude.k_p),
            k_i=axes(k_i, attitude.k_i),
            k_d=axes(k_d, attitude.k_d),
            integral_limit=axes(gravity, attitude.integral_limit),
            output_limit=axes(gravity, attitude.output_limit),
            d_cutoff_hz=axes([MPC_VELD_LP, MPC_VELD_LP], attitude.d_cutoff_hz),
            hover_thrust=vehicle.hover_thrust / vehicle.thrust_max,
            # MPC_THR_MIN is 0.24 of PX4's default hover thrust (0.5): kept as that share of
            # this vehicle's hover, so a vehicle hovering below 0.12 (rotorpy's Hummingbird:
            # 0.098) still has T_min < hover
            thrust_min=MPC_THR_MIN * vehicle.hover_thrust / vehicle.thrust_max / MPC_THR_HOVER,
            drag_per_mass=vehicle.drag_coefficient / vehicle.mass,
        )


@dataclass(frozen=True, eq=False, repr=False)
class State:
    """integral I (…, 3) [m/s²] of the velocity PID, previous_velocity (…, 3) [m/s] and
    acceleration (…, 3) [m/s²], the D term's filtered v̇ (None without x, y, z); attitude: the
    ``pid`` law's State on φ, θ, ψ (None without them)."""

    integral: np.ndarray | None
    previous_velocity: np.ndarray | None
    acceleration: np.ndarray | None
    attitude: pid.State | None

    __repr__ = _readable_repr


@dataclass(frozen=True, eq=False, repr=False)
class Px4PidDiagnostics(LawDiagnostics):
    """LawDiagnostics plus thrust_saturated (…, bool): the thrust vector was cut to T_max
    (or raised to T_min), and tilt_limited (…, bool): MPC_TILTMAX_AIR engaged."""

    thrust_saturated: np.ndarray
    tilt_limited: np.ndarray

    __repr__ = _readable_repr


def torque_limit(gains: Gains, vehicle: NominalVehicle) -> np.ndarray | None:
    """The body-torque box of the φ, θ, ψ cascade (``pid.torque_limit``)."""
    return pid.torque_limit(gains, vehicle)


def _split(gains: Gains, inputs: SubsystemInputs) -> tuple[np.ndarray, np.ndarray]:
    """Positions (in these inputs' last axis) of x, y, z and of the other subsystems."""
    position = np.isin(gains.axis_index, _POSITION_AXES)
    if inputs.shape[-1] != len(gains.axis_index):
        raise GainError(f"PX4PID gains for {len(gains.axis_index)} subsystems, inputs for {inputs.shape[-1]}")
    return np.flatnonzero(position), np.flatnonzero(~position)


def initial_state(gains: Gains, inputs: SubsystemInputs, previous_u: np.ndarray) -> State:
    """The velocity integrator starts on the part of the held command's acceleration
    (F + G u_prev) that the feed-forward does not give (|I_z| ≤ g) — the disturbance the old
    command was holding — and P acts at once: absorbing P too (``pid``'s bumpless start) would
    cancel a start's position offset into the integrator and leave it to unwind at K_i/K_p
    (≈ 4 s with these gains); after a switch the cascade's cross-fade already makes the command
    continuous. The D filter starts at rest on the measured velocity; φ, θ, ψ as
    ``pid.initial_state``."""
    previous_u = np.broadcast_to(np.asarray(previous_u, dtype=float), inputs.shape)
    position, others = _split(gains, inputs)
    integral = previous_velocity = acceleration = None
    if position.size:
        x = inputs.select(position)
        held = x.f_nominal + x.g_nominal * previous_u[..., position]
        integral = held - x.yd_ddot
        gravity = -x.f_nominal[..., 2]
        integral[..., 2] = np.clip(integral[..., 2], -gravity, gravity)
        previous_velocity, acceleration = x.x2.copy(), np.zeros(x.shape)
    attitude = None
    if others.size:
        attitude = pid.initial_state(gains.attitude_gains, inputs.select(others), previous_u[..., others])
    return State(integral=integral, previous_velocity=previous_velocity, acceleration=acceleration, attitude=attitude)


@njit(cache=True, inline="always")
def _constrain_xy(v0x: float, v0y: float, v1x: float, v1y: float, limit: float) -> tuple[float, float]:
    """v0 + s v1 with the largest s in [0, 1] that keeps its norm within `limit` (v0 itself
    scaled to the limit when it alone exceeds it): the position part before the feed-forward."""
    sx, sy = v0x + v1x, v0y + v1y
    if sx * sx + sy * sy <= limit * limit:
        return sx, sy
    n0 = math.sqrt(v0x * v0x + v0y * v0y)
    if n0 >= limit:
        return v0x / n0 * limit, v0y / n0 * limit
    # |v0 + s v1| = limit: a s² + b s + c = 0 with a > 0, c < 0, the positive root
    a = v1x * v1x + v1y * v1y
    b = 2.0 * (v0x * v1x + v0y * v1y)
    c = n0 * n0 - limit * limit
    s = (-b + math.sqrt(b * b - 4.0 * a * c)) / (2.0 * a)
    return v0x + s * v1x, v0y + s * v1y


@njit(cache=True)
def _position_kernel(
    gains: np.ndarray,
    limits: np.ndarray,
    x1: np.ndarray,
    x2: np.ndarray,
    yd: np.ndarray,
    yd_dot: np.ndarray,
    yd_ddot: np.ndarray,
    f: np.ndarray,
    g: np.ndarray,
    integral: np.ndarray,
    previous_velocity: np.ndarray,
    acceleration: np.ndarray,
    dt: float,
    out: np.ndarray,
    flags: np.ndarray,
) -> None:
    """Runs of three (x, y, z) elements, flat (runs·3,). Writes out (4, runs·3): I, v, v̇_f, U;
    flags (2, runs): thrust saturated, tilt limited."""
    xy_speed, up_speed, down_speed, tilt_max, hover, thrust_min, thrust_max, margin, drag = (
        limits[0],
        limits[1],
        limits[2],
        limits[3],
        limits[4],
        limits[5],
        limits[6],
        limits[7],
        limits[8],
    )
    for r in range(x1.shape[0] // 3):
        k = 3 * r
        gravity, mass = -f[k + 2], 1.0 / g[k]
        newtons = mass * gravity / hover  # N per unit of normalised thrust
        vx, vy = _constrain_xy(
            gains[0, _GAINS.k_outer] * (yd[k] - x1[k]),
            gains[1, _GAINS.k_outer] * (yd[k + 1] - x1[k + 1]),
            yd_dot[k],
            yd_dot[k + 1],
            xy_speed,
        )
        vz = min(max(gains[2, _GAINS.k_outer] * (yd[k + 2] - x1[k + 2]) + yd_dot[k + 2], -down_speed), up_speed)
        error = (vx - x2[k], vy - x2[k + 1], vz - x2[k + 2])
        accel = np.empty(3)
        for i in range(3):
            p = gains[i]
            rate = pid.filtered_rate(
                acceleration[k + i], x2[k + i], previous_velocity[k + i], p[_GAINS.d_time_constant], dt
            )
            out[1, k + i], out[2, k + i] = x2[k + i], rate
            held = integral[k + i] if i < 2 else min(max(integral[k + i], -gravity), gravity)
            feed_forward = yd_ddot[k + i] + drag * yd_dot[k + i]
            accel[i] = feed_forward + p[_GAINS.k_p] * error[i] + held - p[_GAINS.k_d] * rate
        # body z from the horizontal acceleration and g (decoupled from a_z), tilt-limited
        bx, by, bz = accel[0], accel[1], gravity
        norm = math.sqrt(bx * bx + by * by + bz * bz)
        bx, by, bz = bx / norm, by / norm, bz / norm
        tilt_limited = bz < math.cos(tilt_max)
        if tilt_limited:
            horizontal = math.sqrt(bx * bx + by * by)
            bx, by, bz = (
                math.sin(tilt_max) * bx / horizontal,
                math.sin(tilt_max) * by / horizontal,
                math.cos(tilt_max),
            )
        collective = max(mass * (accel[2] + gravity) / bz, thrust_min * newtons)
        tx, ty, tz = collective * bx, collective * by, collective * bz
        # integrator held on z while the vertical thrust is at a limit in the direction of the error
        ez = error[2]
        if (tz <= thrust_min * newtons and ez <= 0.0) or (tz >= thrust_max * newtons and ez >= 0.0):
            ez = 0.0
        # vertical priority, keeping a horizontal margin
        t_max = thrust_max * newtons
        txy = math.sqrt(tx * tx + ty * ty)
        allocated = min(txy, margin * newtons)
        tz = min(tz, math.sqrt(max(t_max * t_max - allocated * allocated, 0.0)))
        txy_max = math.sqrt(max(t_max * t_max - tz * tz, 0.0))
        saturated = collective == thrust_min * newtons or tz < collective * bz
        if txy > txy_max:
            tx, ty = tx / txy * txy_max, ty / txy * txy_max
            saturated = True
        # tracking anti-windup on x, y: the part of a_sp,xy that was not produced unwinds I
        px, py = tx / mass, ty / mass
        ax, ay = accel[0], accel[1]
        if ax * ax + ay * ay > px * px + py * py:
            ax, ay = ax - px, ay - py
        else:
            ax, ay = 0.0, 0.0
        arw = 2.0 / gains[0, _GAINS.k_p]
        errors = (error[0] - arw * ax, error[1] - arw * ay, ez)
        for i in range(3):
            value = integral[k + i] + gains[i, _GAINS.k_i] * errors[i] * dt
            out[0, k + i] = value if i < 2 else min(max(value, -gravity), gravity)
        out[3, k], out[3, k + 1], out[3, k + 2] = tx, ty, math.sqrt(tx * tx + ty * ty + tz * tz)
        flags[0, r], flags[1, r] = saturated, tilt_limited


def step(gains: Gains, state: State, inputs: SubsystemInputs, dt: float) -> tuple[State, np.ndarray, Px4PidDiagnostics]:
    """One sample: the vector position controller on x, y, z, ``pid.step`` on the others."""
    position, others = _split(gains, inputs)
    u = np.empty(inputs.shape)
    batch = inputs.shape[:-1]
    thrust_saturated, tilt_limited = np.zeros(batch, dtype=bool), np.zeros(batch, dtype=bool)
    integral = previous_velocity = acceleration = attitude = None
    if position.size:
        x = inputs if others.size == 0 else inputs.select(position)
        shape = x.shape
        integral_in, previous_in, acceleration_in = flats(
            shape, state.integral, state.previous_velocity, state.acceleration
        )
        out, out_flat = output(4, shape)
        flags = np.empty((2, int(np.prod(batch, dtype=np.int64))), dtype=bool)
        _position_kernel(
            gains.position_rows,
            gains.position_limits,
            *input_flats(x),
            integral_in,
            previous_in,
            acceleration_in,
            float(dt),
            out_flat,
            flags,
        )
        integral, previous_velocity, acceleration, u[..., position] = out
        thrust_saturated, tilt_limited = flags[0].reshape(batch), flags[1].reshape(batch)
    if others.size:
        attitude, u[..., others], _ = pid.step(gains.attitude_gains, state.attitude, inputs.select(others), dt)
    new_state = trusted_record(
        State, integral=integral, previous_velocity=previous_velocity, acceleration=acceleration, attitude=attitude
    )
    diagnostics = trusted_record(
        Px4PidDiagnostics,
        adaptive_norm=np.zeros(inputs.shape),
        thrust_saturated=thrust_saturated,
        tilt_limited=tilt_limited,
    )
    return new_state, u, diagnostics
