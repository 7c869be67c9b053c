"""Second-order command filter: y, y', y'' of a raw command without differencing.

For roll and pitch the reference is II.29's output, which has no analytic derivatives
(`controllers.md`, common notation). The filter

    y'' = w_n^2 (u - y) - 2 zeta w_n y'

is discretised exactly for a command held over each step (zero-order hold): the transition
matrix exp(A h) has its eigenvalues inside the unit circle for every h > 0, so the filter is
stable at any control rate. It starts from the current value with zero derivatives, so
switching it in causes no step. An optional rate limit clips y' and reports it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit
from scipy.linalg import expm

from fcservice.control.kernel_arrays import flat

__all__ = [
    "CommandFilter",
    "CommandFilterParameterError",
    "CommandFilterState",
    "FilteredCommand",
    "initial_state",
    "step",
]


class CommandFilterParameterError(ValueError):
    """Command-filter parameters that do not define a stable filter."""


@dataclass(frozen=True, eq=False)
class CommandFilter:
    """Natural frequency w_n [rad/s] and damping zeta (scalars or per-subsystem arrays), the
    step dt [s] and an optional rate limit [unit/s]; holds the discretised coefficients."""

    natural_frequency: np.ndarray | float
    damping: np.ndarray | float
    dt: float
    rate_max: np.ndarray | float | None = None
    transition: np.ndarray = field(init=False, repr=False)  # exp(A dt), (..., 2, 2)
    input_gain: np.ndarray = field(init=False, repr=False)  # (I - exp(A dt)) e_1, (..., 2)
    # the entries of both, sliced once: ((Phi00, Phi01, gain0), (Phi10, Phi11, gain1))
    coefficients: tuple[tuple[np.ndarray, ...], ...] = field(init=False, repr=False)
    # what the kernel reads: (..., 7) rows [Phi00, Phi01, gain0, Phi10, Phi11, gain1, rate_max]
    # (rate_max = inf without a limit) over the parameters' own shape
    kernel_coefficients: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        wn = np.asarray(self.natural_frequency, dtype=float)
        zeta = np.asarray(self.damping, dtype=float)
        if not (np.all(np.isfinite(wn)) and np.all(wn > 0.0)):
            raise CommandFilterParameterError(f"natural_frequency must be finite and > 0 rad/s, got {wn!r}")
        if not (np.all(np.isfinite(zeta)) and np.all(zeta > 0.0)):
            raise CommandFilterParameterError(f"damping must be finite and > 0, got {zeta!r}")
        if not (math.isfinite(self.dt) and self.dt > 0.0):
            raise CommandFilterParameterError(f"dt must be a finite number > 0 s, got {self.dt!r}")
        if self.rate_max is not None:
            rate_max = np.asarray(self.rate_max, dtype=float)
            if np.any(np.isnan(rate_max)) or np.any(rate_max <= 0.0):
                raise CommandFilterParameterError(f"rate_max must be > 0 (or None), got {rate_max!r}")
            object.__setattr__(self, "rate_max", rate_max)
        wn, zeta = np.broadcast_arrays(wn, zeta)
        a = np.zeros(wn.shape + (2, 2))
        a[..., 0, 1] = 1.0
        a[..., 1, 0] = -(wn**2)
        a[..., 1, 1] = -2.0 * zeta * wn
        transition = expm(a * self.dt)
        # Unit DC gain: for a held command u the state moves to [u, 0], so
        # s_{k+1} = Phi s_k + (I - Phi) [u, 0]^T.
        input_gain = np.eye(2)[..., 0] - transition[..., :, 0]
        object.__setattr__(self, "natural_frequency", wn)
        object.__setattr__(self, "damping", zeta)
        object.__setattr__(self, "transition", transition)
        object.__setattr__(self, "input_gain", input_gain)
        object.__setattr__(
            self,
            "coefficients",
            tuple((transition[..., row, 0], transition[..., row, 1], input_gain[..., row]) for row in (0, 1)),
        )
        limit = np.inf if self.rate_max is None else self.rate_max
        columns = np.broadcast_arrays(*(c for row in self.coefficients for c in row), np.asarray(limit, dtype=float))
        object.__setattr__(self, "kernel_coefficients", np.ascontiguousarray(np.stack(columns, axis=-1)))


@dataclass(frozen=True, eq=False)
class CommandFilterState:
    """Filter state: output y and its rate y', each (..., n)."""

    value: np.ndarray
    rate: np.ndarray


@dataclass(frozen=True, eq=False)
class FilteredCommand:
    """One step's output: y, y', y'' (..., n) and where the rate limit engaged."""

    value: np.ndarray
    rate: np.ndarray
    acceleration: np.ndarray
    rate_limited: np.ndarray


def initial_state(command_filter: CommandFilter, value: np.ndarray) -> CommandFilterState:
    """Start at the current value with zero derivatives (no step on switch-in)."""
    value = np.asarray(value, dtype=float)
    return CommandFilterState(value=value, rate=np.zeros_like(value))


def step(
    command_filter: CommandFilter, state: CommandFilterState, command: np.ndarray
) -> tuple[CommandFilterState, FilteredCommand]:
    """Advance one step dt with the raw command held; returns the new state and y, y', y''.

    y'' is the mean acceleration over the step, (y'_{k+1} - y'_k)/dt. The end-of-step value
    w_n^2 (u_k - y) - 2 zeta w_n y' is not used: under a held (staircase) command it is off by
    about w_n^2 u' dt, which is large for a fast filter; the mean is exact for the sampled
    filter, sums back to y', and is zero while the rate limit holds y' constant.
    """
    command = np.asarray(command, dtype=float)
    value, rate = np.asarray(state.value, dtype=float), np.asarray(state.rate, dtype=float)
    shape = np.broadcast_shapes(value.shape, rate.shape, command.shape, command_filter.kernel_coefficients.shape[:-1])
    value, rate, acceleration, rate_limited = _step_kernel(
        element_coefficients(command_filter, shape),
        flat(value, shape),
        flat(rate, shape),
        flat(command, shape),
        command_filter.dt,
    )
    value, rate, acceleration, rate_limited = (a.reshape(shape) for a in (value, rate, acceleration, rate_limited))
    return (
        CommandFilterState(value=value, rate=rate),
        FilteredCommand(value=value, rate=rate, acceleration=acceleration, rate_limited=rate_limited),
    )


def element_coefficients(command_filter: CommandFilter, shape: tuple[int, ...]) -> np.ndarray:
    """The kernel's coefficient rows (m, 7) for commands of `shape`: element k of the flattened
    commands uses row k % m (the parameters repeat over the leading axes)."""
    coefficients = command_filter.kernel_coefficients
    parameter_shape = coefficients.shape[:-1]
    if shape[len(shape) - len(parameter_shape) :] != parameter_shape:
        # parameters with leading axes of their own: one row per element
        coefficients = np.broadcast_to(coefficients, shape + (7,)).copy()
    return coefficients.reshape(-1, 7)


@njit(cache=True)
def step_element(
    coefficients: np.ndarray, value: float, rate: float, command: float, dt: float
) -> tuple[float, float, float, bool]:
    """(y, y', y'', rate limited) after one step of one filtered command; `coefficients` is one
    row of `CommandFilter.kernel_coefficients`."""
    new_value = coefficients[0] * value + coefficients[1] * rate + coefficients[2] * command
    new_rate = coefficients[3] * value + coefficients[4] * rate + coefficients[5] * command
    limit = coefficients[6]
    rate_limited = abs(new_rate) > limit
    new_rate = min(max(new_rate, -limit), limit)
    return new_value, new_rate, (new_rate - rate) / dt, rate_limited


@njit(cache=True)
def _step_kernel(
    coefficients: np.ndarray, value: np.ndarray, rate: np.ndarray, command: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    size, period = value.shape[0], coefficients.shape[0]  # parameters repeat over the leading axes
    new_value, new_rate, acceleration = np.empty(size), np.empty(size), np.empty(size)
    rate_limited = np.empty(size, dtype=np.bool_)
    for k in range(size):
        new_value[k], new_rate[k], acceleration[k], rate_limited[k] = step_element(
            coefficients[k % period], value[k], rate[k], command[k], dt
        )
    return new_value, new_rate, acceleration, rate_limited
