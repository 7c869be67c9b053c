"""Law switching in flight, bumpless: the state right after a switch (`switched`), the cross-fade
weight (`transfer_weight`), and the laws run on one subsystem group, the old one beside the new
during a transfer (`run_group`).

The new law's state is built from the current signals and the previous command
(``initial_state(gains, inputs, previous_u)``: its operators start on the current signal, the
networks from the previous command), and for ``transfer_time`` the old law keeps running beside
it while the command cross-fades from the old law's output to the new one's (smoothstep weight).
A decaying offset alone would not do: several laws have a fast transient of their own in their
first steps after a start (FOBC's D^q ė1 onset, a sliding-mode law reaching its surface), which
the fade hides while it settles.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from fcservice.control.cascade_kernels import torque_bounds_kernel
from fcservice.control.cascade_state import CascadeConfig, CascadeState, Transfer
from fcservice.control.subsystems import POSITION, SubsystemInputs

__all__ = ["run_group", "switched", "transfer_weight"]


def switched(
    config: CascadeConfig, state: CascadeState, immediate: bool = False, previous_u: np.ndarray | None = None
) -> CascadeState:
    """The state right after a switch away from ``config`` (the law in command until now):
    the old law moves into a `Transfer`, the new one starts at the next step.

    ``immediate``: a take-over from a law that is not to be trusted any more — no transfer,
    the new law starts from ``previous_u`` (six U, AXES order; None: the command the
    reference's acceleration asks for, hover at rest) and the command filter starts again on
    the measured attitude; the last step may be taken again at its own time (its t is
    forgotten: the step before it is the previous one)."""
    if immediate:
        u = None if previous_u is None else np.array(previous_u, dtype=float)
        return replace(
            state,
            position_law=None,
            attitude_law=None,
            attitude_filter=None,
            u=u,
            transfer=None,
            t=state.t_before,
            t_before=None,
        )
    if state.u is None:
        return replace(state, position_law=None, attitude_law=None, transfer=None)
    old = Transfer(config, state.position_law, state.attitude_law)
    return replace(state, position_law=None, attitude_law=None, transfer=old)


def transfer_weight(elapsed: float, transfer_time: float) -> float:
    """The new law's share of the command, elapsed [s] after the switch: the smoothstep
    3x² − 2x³ of x = elapsed/transfer_time, so the command and its rate are continuous."""
    x = min(max(elapsed / transfer_time, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


def _with_bounds(inputs: SubsystemInputs, lower: np.ndarray, upper: np.ndarray) -> SubsystemInputs:
    return SubsystemInputs.trusted(
        inputs.x1, inputs.x2, inputs.yd, inputs.yd_dot, inputs.yd_ddot, inputs.f_nominal, inputs.g_nominal, lower, upper
    )


def _run_law(
    config: CascadeConfig,
    law_state: Any,
    inputs: SubsystemInputs,
    axes: slice,
    previous_u: np.ndarray,
    dt: float,
    torque_map: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray | None]:
    """One law step over the interval dt on a group of subsystems; builds the law state first
    when there is none.
    Returns (law state, U, adaptive norm, where the torque limit bound U (None: nowhere)).

    With the attitude group's `torque_map` (A, c, thrust as rows) and a law that limits its
    command, a step whose torque A U + c is not feasible is taken again from the same state
    with bounds on U at the command the feasible torque delivers, so the law's anti-windup holds
    what the rotors give (the law's step is pure: the second call sees the same state)."""
    gains = config.position_gains if axes == POSITION else config.attitude_gains
    if law_state is None:
        law_state = config.module.initial_state(gains, inputs, previous_u[..., axes])
    if not config.limits_torque:  # only a law that limits its command is held to the torque limit
        torque_map = None
    if torque_map is not None:  # the limit is on the torque, not a box in U
        inputs = _with_bounds(inputs, *config.no_bounds(inputs.shape))
    new_state, u, diagnostics = config.module.step(gains, law_state, inputs, dt)
    bound = None
    if torque_map is not None:
        a, c, thrust = torque_map
        bound, lower, upper = np.empty(u.shape, dtype=bool), np.empty(u.shape), np.empty(u.shape)
        if torque_bounds_kernel(
            a, c, np.ascontiguousarray(u, dtype=float), thrust, config.rotors, config.torque_limit, bound, lower, upper
        ):
            bounded = _with_bounds(inputs, lower, upper)
            new_state, u, diagnostics = config.module.step(gains, law_state, bounded, dt)
    return new_state, u, np.asarray(diagnostics.adaptive_norm), bound


def run_group(
    config: CascadeConfig,
    state: CascadeState,
    transfer: Transfer | None,
    weight: float,
    inputs: SubsystemInputs,
    axes: slice,
    previous_u: np.ndarray,
    dt: float,
    torque_map: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> tuple[Any, Transfer | None, np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """The active law on one group, cross-faded with the old one during a transfer.

    Returns (law state, transfer, U commanded, U of the active law, adaptive norm, where the
    active law's U was bound by the torque limit (None: nowhere))."""
    name = "position_law" if axes == POSITION else "attitude_law"
    law_state, u_new, norm, bound = _run_law(config, getattr(state, name), inputs, axes, previous_u, dt, torque_map)
    old_state = getattr(transfer, name) if transfer is not None else None
    if transfer is None or old_state is None:
        return law_state, transfer, u_new, u_new, norm, bound
    old_state, u_old, _, _ = _run_law(transfer.config, old_state, inputs, axes, previous_u, dt, torque_map)
    transfer = replace(transfer, **{name: old_state})
    return law_state, transfer, weight * u_new + (1.0 - weight) * u_old, u_new, norm, bound
