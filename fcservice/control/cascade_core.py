"""The pure cascade step: `cascade_step(config, state, t, vehicle_state, reference)` → (new state,
`Command`). `cascade.FlightController` is the thin stateful shell around it.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from fcservice.control import command_filter
from fcservice.control.cascade_kernels import (
    attitude_command_kernel,
    commands_kernel,
    measured_kernel,
    torque_kernel,
)
from fcservice.control.cascade_state import RATE_AVERAGING, CascadeConfig, CascadeState, step_interval
from fcservice.control.command_filter import CommandFilterState, element_coefficients
from fcservice.control.subsystems import ATTITUDE, AXES, POSITION, SubsystemInputs
from fcservice.control.switching import run_group, transfer_weight
from fcservice.control.types import Command, ControlInputError, Diagnostics, Reference, VehicleState, trusted_record

__all__ = ["cascade_step"]


def _batch(vectors: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """`vectors` broadcast to `shape` (itself when it has that shape already: the common case)."""
    return vectors if vectors.shape == shape else np.broadcast_to(vectors, shape)


def _rows(a: np.ndarray, lead: tuple[int, ...]) -> np.ndarray:
    """`a` (..., k) C-contiguous over the batch `lead` (itself in the common case; a copy when
    it has to be broadcast). The kernels take any batch axes and flatten them themselves."""
    if a.shape[:-1] != lead:
        a = np.broadcast_to(a, lead + a.shape[-1:]).copy()
    return np.ascontiguousarray(a)


def _per_run(a: np.ndarray, lead: tuple[int, ...]) -> np.ndarray:
    """A per-run scalar: one value for all runs (shape ()) or one per run (`lead`)."""
    if a.shape != lead and a.shape != ():
        a = np.broadcast_to(a, lead).copy()
    return np.ascontiguousarray(a, dtype=float)


_NO_RIG_REFERENCES = np.empty((3, 0, 3))
# Stand-ins for the arrays an output mode does not have, one per number of axes, so the
# kernels see the same array types (one compiled version) in every mode for a given batch.
_PLACEHOLDERS = tuple(np.zeros((0,) * ndim) if ndim else np.zeros(()) for ndim in range(8))


def cascade_step(
    config: CascadeConfig,
    state: CascadeState,
    t: float,
    vehicle_state: VehicleState,
    reference: Reference,
) -> tuple[CascadeState, Command]:
    """One control step: validated inputs in, the new cascade state and the `Command` out."""
    batch_shape = vehicle_state.batch_shape
    if reference.batch_shape != batch_shape:
        batch_shape = np.broadcast_shapes(batch_shape, reference.batch_shape)
    if state.batch_shape is not None and batch_shape != state.batch_shape:
        raise ControlInputError(f"batch shape changed from {state.batch_shape} to {batch_shape}; call reset() first")
    dt = step_interval(config.dt, state.t, t)
    vehicle = config.vehicle
    vectors = (*batch_shape, 3)
    signals = np.empty((8, *vectors))
    measured_kernel(
        _rows(vehicle_state.quaternion, batch_shape),
        _rows(vehicle_state.body_rates, batch_shape),
        _rows(vehicle_state.position, batch_shape),
        _rows(vehicle_state.velocity, batch_shape),
        config.model,
        config.tilt_compensation_floor,
        signals,
    )
    position, velocity, f_position, g_position, euler, euler_rates, f_attitude, g_attitude = signals

    previous_u = state.u
    if previous_u is None:
        previous_u = np.zeros((*batch_shape, len(AXES)))
        previous_u[..., 2] = vehicle.hover_thrust
    transfer = state.transfer
    if transfer is not None and transfer.t_start is None:
        transfer = replace(transfer, t_start=float(t))
    weight = (
        1.0
        if transfer is None or transfer.t_start is None
        else transfer_weight(t - transfer.t_start, config.transfer_time)
    )
    position_law, attitude_law, filter_state = state.position_law, state.attitude_law, state.attitude_filter

    free_flight = not reference.is_attitude_only
    yaw: tuple[np.ndarray, np.ndarray, np.ndarray]
    if free_flight:
        # `Reference` made these arrays (velocity and acceleration zero when not given)
        assert reference.position is not None and reference.velocity is not None and reference.acceleration is not None
        assert isinstance(reference.yaw, np.ndarray) and isinstance(reference.yaw_rate, np.ndarray)
        assert isinstance(reference.yaw_acceleration, np.ndarray)
        inputs = SubsystemInputs.trusted(
            position,
            velocity,
            _batch(reference.position, vectors),
            _batch(reference.velocity, vectors),
            _batch(reference.acceleration, vectors),
            f_position,
            g_position,
        )
        position_law, transfer, u_position, active_position, norm_position, _ = run_group(
            config, state, transfer, weight, inputs, POSITION, previous_u, dt, None
        )
        if filter_state is None:
            filter_state = command_filter.initial_state(config.attitude_filter, np.ascontiguousarray(euler[..., :2]))
        output = config.output
        yaw = (reference.yaw, reference.yaw_rate, reference.yaw_acceleration)
        if reference.yaw.shape or reference.yaw_rate.shape or reference.yaw_acceleration.shape:
            yaw = (_per_run(yaw[0], batch_shape), _per_run(yaw[1], batch_shape), _per_run(yaw[2], batch_shape))
        filter_in = (filter_state.value, filter_state.rate)  # the cascade's own: contiguous, this batch
        rig_references = _NO_RIG_REFERENCES
    else:
        # `Reference` made these arrays (rates zero when not given)
        assert reference.attitude is not None and reference.attitude_rate is not None
        assert reference.attitude_acceleration is not None
        u_position = np.zeros(vectors)
        u_position[..., 2] = vehicle.hover_thrust
        active_position, norm_position = u_position, np.zeros(vectors)
        output = "torque"
        yaw = (_PLACEHOLDERS[len(batch_shape)],) * 3
        filter_in = (_PLACEHOLDERS[len(batch_shape) + 1], _PLACEHOLDERS[len(batch_shape) + 1])
        rig_references = np.stack(
            [
                _rows(a, batch_shape).reshape(-1, 3)
                for a in (reference.attitude, reference.attitude_rate, reference.attitude_acceleration)
            ]
        )
    torque_output = output == "torque"
    u_position = np.ascontiguousarray(u_position, dtype=float)
    thrust, clips = np.empty(batch_shape), np.empty((2, *batch_shape), dtype=bool)
    filter_out, references = np.empty((2, *batch_shape, 2)), np.empty((4, *vectors))
    # (A, c) of the torque map for torque output, the attitude target for attitude output
    vector, matrix = _PLACEHOLDERS[len(vectors)], _PLACEHOLDERS[len(vectors) + 1]
    attitude: np.ndarray | None
    body_rates: np.ndarray | None
    if torque_output:
        a, c, attitude, body_rates = np.empty((*vectors, 3)), np.empty(vectors), vector, vector
    else:
        a, c, attitude, body_rates = matrix, vector, np.empty((*batch_shape, 4)), np.empty(vectors)
    attitude_filter, filter_rows = config.attitude_filter_at(dt)
    attitude_command_kernel(
        u_position,
        signals,
        free_flight,
        torque_output,
        yaw[0],
        yaw[1],
        yaw[2],
        rig_references,
        filter_in[0],
        filter_in[1],
        element_coefficients(attitude_filter, (*batch_shape, 2)) if filter_rows is None else filter_rows,
        dt,
        config.limits,
        config.inertia,
        thrust,
        clips,
        filter_out,
        references,
        a,
        c,
        attitude,
        body_rates,
    )
    if free_flight:
        filter_state = trusted_record(CommandFilterState, value=filter_out[0], rate=filter_out[1])
    yd, yd_dot, yd_ddot, attitude_reference = references

    if torque_output:
        inputs = SubsystemInputs.trusted(euler, euler_rates, yd, yd_dot, yd_ddot, f_attitude, g_attitude)
        attitude_law, transfer, u_attitude, active_attitude, norm_attitude, bound = run_group(
            config, state, transfer, weight, inputs, ATTITUDE, previous_u, dt, (a, c, thrust)
        )
        u_attitude = np.ascontiguousarray(u_attitude, dtype=float)
        torque, torque_clipped = np.empty(vectors), np.zeros(vectors, dtype=bool) if bound is None else bound
        torque_kernel(
            a, c, u_attitude, thrust, config.limits_torque, config.rotors, config.torque_limit, torque, torque_clipped
        )
        attitude = body_rates = None
    else:
        u_attitude = active_attitude = norm_attitude = np.zeros(vectors)
        torque, torque_clipped = None, np.zeros(vectors, dtype=bool)
    commands = np.empty((3, *batch_shape, len(AXES)))
    commands_kernel(
        u_position,
        np.ascontiguousarray(active_position, dtype=float),
        np.ascontiguousarray(norm_position, dtype=float),
        u_attitude,
        np.ascontiguousarray(active_attitude, dtype=float),
        np.ascontiguousarray(norm_attitude, dtype=float),
        commands,
    )
    u_cmd, adaptive_norm, switch_offset = commands

    mean_interval, intervals = state.mean_interval, state.intervals
    if state.t is not None:  # the measured interval, before rounding and bounds
        interval = t - state.t
        mean_interval = (
            interval
            if mean_interval is None
            else mean_interval + (interval - mean_interval) / min(intervals + 1, RATE_AVERAGING)
        )
        intervals += 1
    new_state = trusted_record(
        CascadeState,
        t=float(t),
        batch_shape=batch_shape,
        position_law=position_law,
        attitude_law=attitude_law,
        attitude_filter=filter_state,
        u=u_cmd,
        transfer=transfer if weight < 1.0 else None,
        t_before=state.t,
        mean_interval=mean_interval,
        intervals=intervals,
    )
    diagnostics = trusted_record(
        Diagnostics,
        law=config.law,
        preset=config.preset,
        tilt_clipped=clips[1],
        thrust_clipped=clips[0],
        torque_clipped=torque_clipped,
        adaptive_norm=adaptive_norm,
        switch_offset=switch_offset,
        dt=dt,
    )
    command = trusted_record(
        Command,
        thrust=thrust,
        torque=torque,
        attitude=attitude,
        body_rates=body_rates,
        u=u_cmd,
        attitude_reference=attitude_reference,
        diagnostics=diagnostics,
    )
    return new_state, command
