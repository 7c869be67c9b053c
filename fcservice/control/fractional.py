"""Fractional-order operators D^alpha, alpha in (-1, 1), on sampled signals (IV.1-IV.6).

Default: Oustaloup's recursive approximation of s^alpha on [w_b, w_h] in FOMCON's form,

    s^alpha ~ K prod_{k=-N..N} (s + w'_k)/(s + w_k),      K = w_h^alpha
    w'_k = w_b (w_h/w_b)^((k + N + (1 - alpha)/2)/(2N + 1))      (zeros)
    w_k  = w_b (w_h/w_b)^((k + N + (1 + alpha)/2)/(2N + 1))      (poles)

2N + 1 first-order sections, each discretised by the bilinear transform at the control step
h (so every corner must stay below 2/h), run in cascade: O(N) work per sample, independent
of how long the signal has been running. alpha may differ per subsystem (last axis).

Varying step: a section's bilinear map is the trapezoidal rule on its state, and
y_n = b0(h_n) u_n + b1(h_n) u_{n-1} - a1(h_n) y_{n-1} is that rule exactly for a step h_n of its
own. So the memory is the last sample itself (each section's input, and the last one's output:
2N + 2 values, the same whatever h is), and `FractionalOperator.at` gives the coefficients of
the same continuous filter at another step: a controller whose states come late or jittery
advances its operators by the actual interval. The band is checked against the nominal step
only; for a step longer than 2/w_h a section's discrete pole is negative real (still stable:
the bilinear map is A-stable) and its phase warps near w_h, far above the signals' band.

Caputo (IV.3): the operator acts on x - x(t0), where t0 is when `initial_state` was called.
That is also what makes switching bumpless: the output starts at 0 and the filter never
sees a step from 0 to x(t0).

Finite DC gain: below w_b the approximation is flat, with gain w_b^alpha. For alpha < 0
(the integral D^-r) the true operator grows without bound on a constant input
(c t^r / Gamma(1 + r)), whereas the filter settles at c w_b^-r (about 2c for the default
w_b = 1e-3 and r = 0.1). For alpha > 0 a constant gives w_b^alpha c instead of 0, a small
offset (0.13 c at alpha = 0.3) that builds up only over times ~1/w_b.

Reference: Grunwald-Letnikov with memory L (short-memory principle; L = None keeps it all),

    D^alpha x(t_n) ~ h^-alpha sum_{j=0}^{min(n, L)} w_j x(t_{n-j}),   w_0 = 1,
    w_j = w_{j-1} (1 - (alpha + 1)/j)

which converges O(h) to the Riemann-Liouville (here: Caputo, by the same shift) derivative.
It costs O(L) per sample and is not the default.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field
from typing import overload

import numpy as np
from numba import njit

__all__ = [
    "DEFAULT_BAND",
    "DEFAULT_ORDER",
    "FractionalOperator",
    "FractionalParameterError",
    "FractionalState",
    "GrunwaldLetnikov",
    "GrunwaldLetnikovState",
    "dc_gain",
    "grunwald_letnikov_weights",
    "initial_state",
    "oustaloup",
    "step",
]

# rad/s. w_b = 1e-3 keeps the flat low end (time constant 1000 s) out of 20 s signals; w_h =
# 300 = 1.2/h at 250 Hz puts the upper edge 1.5 decades above 10 rad/s. Measured at h = 1/250
# s (tests/fcservice/control/test_fractional.py): within 1.6 % (q = 0.3) and 0.6 % (r = 0.1)
# of the exact response for sines in [0.1, 10] rad/s and t, t^2 over 1-20 s.
DEFAULT_BAND = (1e-3, 300.0)
DEFAULT_ORDER = 3  # N: 2N + 1 = 7 zero/pole pairs, "the three-order approximation" of IV.6


_KEPT_STEPS = 64


class FractionalParameterError(ValueError):
    """A fractional order, band, step or memory that cannot be used."""


def _check_alpha(alpha: np.ndarray | float) -> np.ndarray:
    alpha = np.asarray(alpha, dtype=float)
    if not (np.all(np.isfinite(alpha)) and np.all(np.abs(alpha) < 1.0)):
        raise FractionalParameterError(f"the order alpha must lie in (-1, 1), got {alpha!r}")
    return alpha


def _check_dt(dt: float) -> None:
    if isinstance(dt, bool) or not (isinstance(dt, numbers.Real) and math.isfinite(dt) and dt > 0.0):
        raise FractionalParameterError(f"dt must be a finite number > 0 s, got {dt!r}")


@dataclass(frozen=True, eq=False)
class FractionalOperator:
    """A discretised Oustaloup filter: per-section coefficients (alpha.shape + (2N+1,)) of
    y = b0 x + b1 x[-1] - a1 y[-1], and the gain K. Build it with `oustaloup`."""

    alpha: np.ndarray
    dt: float
    band: tuple[float, float]
    order: int
    gain: np.ndarray = field(repr=False)
    b0: np.ndarray = field(repr=False)
    b1: np.ndarray = field(repr=False)
    a1: np.ndarray = field(repr=False)
    # gain (k,), b0, b1, a1 (k, 2N+1) over the k = alpha.size operators: what the kernel reads
    kernel_rows: tuple[np.ndarray, ...] = field(init=False, repr=False)
    # `at`'s operators of other steps, by dt (a stream's few repeating intervals)
    _steps: dict[float, FractionalOperator] = field(init=False, repr=False, default_factory=dict)

    def __post_init__(self) -> None:
        pairs = self.b0.shape[-1]
        rows = [np.array(np.reshape(self.gain, -1), dtype=float)]
        rows += [np.array(c.reshape(-1, pairs), dtype=float) for c in (self.b0, self.b1, self.a1)]
        object.__setattr__(self, "kernel_rows", tuple(rows))

    def at(self, dt: float) -> FractionalOperator:
        """The same continuous filter (alpha, band, order) discretised at the step dt [s] (module
        notes: the band was checked against this operator's own step, not against dt). Itself
        at its own step; the others are kept, a few dozen at most."""
        if dt == self.dt:
            return self
        operator = self._steps.get(dt)
        if operator is None:
            _check_dt(dt)
            if len(self._steps) >= _KEPT_STEPS:
                self._steps.clear()
            operator = self._steps[dt] = _bilinear(self.alpha, float(dt), self.band, self.order)
        return operator


def oustaloup(
    alpha: np.ndarray | float,
    dt: float,
    band: tuple[float, float] | None = None,
    order: int = DEFAULT_ORDER,
) -> FractionalOperator:
    """Oustaloup's approximation of s^alpha (FOMCON form, 2N+1 pairs), bilinear at step dt.

    `band` = (w_b, w_h) [rad/s]; the default is `DEFAULT_BAND`, with w_h lowered to 0.6 * 2/dt
    below 250 Hz (accuracy near 10 rad/s then degrades: the upper edge comes closer). w_h must
    be below 2/dt, the bilinear map's Nyquist-safe limit.
    """
    alpha = _check_alpha(alpha)
    _check_dt(dt)
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or order < 1:
        raise FractionalParameterError(f"order N must be an integer >= 1, got {order!r}")
    if band is None:
        band = (DEFAULT_BAND[0], min(DEFAULT_BAND[1], 1.2 / dt))
    low, high = (float(b) for b in band)
    if not (math.isfinite(low) and math.isfinite(high) and 0.0 < low < high):
        raise FractionalParameterError(f"band must be 0 < w_b < w_h (finite, rad/s), got {band!r}")
    if high >= 2.0 / dt:
        raise FractionalParameterError(
            f"w_h = {high:g} rad/s must be below 2/dt = {2.0 / dt:g} rad/s for the bilinear map; "
            "lower the band or raise the control rate"
        )
    return _bilinear(alpha, float(dt), (low, high), int(order))


def _bilinear(alpha: np.ndarray, dt: float, band: tuple[float, float], order: int) -> FractionalOperator:
    """`oustaloup`'s filter on `band` at the step dt, unchecked."""
    low, high = band
    k = np.arange(-order, order + 1)
    pairs = 2 * order + 1
    a = alpha[..., None]
    zeros = low * (high / low) ** ((k + order + (1.0 - a) / 2.0) / pairs)
    poles = low * (high / low) ** ((k + order + (1.0 + a) / 2.0) / pairs)
    c = 2.0 / dt  # s -> c (1 - q^-1)/(1 + q^-1)
    return FractionalOperator(
        alpha=alpha,
        dt=dt,
        band=(low, high),
        order=order,
        gain=high**alpha,
        b0=(c + zeros) / (c + poles),
        b1=(zeros - c) / (c + poles),
        a1=(poles - c) / (c + poles),
    )


def dc_gain(operator: FractionalOperator) -> np.ndarray:
    """Gain of the discretised filter at zero frequency, = w_b^alpha (see the module notes)."""
    gain: np.ndarray = operator.gain * np.prod((operator.b0 + operator.b1) / (1.0 + operator.a1), axis=-1)
    return gain


@dataclass(frozen=True, eq=False)
class GrunwaldLetnikov:
    """The Grunwald-Letnikov reference operator: order alpha, step dt [s], memory L samples
    (None: the whole history, O(n) per sample)."""

    alpha: np.ndarray
    dt: float
    memory: int | None = None
    # alpha and h^-alpha (k,) over the k = alpha.size operators: what the kernel reads
    kernel_rows: tuple[np.ndarray, ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "alpha", _check_alpha(self.alpha))
        _check_dt(self.dt)
        if self.memory is not None and (
            isinstance(self.memory, bool) or not isinstance(self.memory, (int, np.integer)) or self.memory < 1
        ):
            raise FractionalParameterError(f"memory L must be an integer >= 1 or None, got {self.memory!r}")
        flat = self.alpha.reshape(-1)
        object.__setattr__(self, "kernel_rows", (flat.copy(), self.dt ** (-flat)))


@dataclass(frozen=True, eq=False)
class FractionalState:
    """Oustaloup state: the last sample, (..., n, 2N+2) — each section's input, then the last
    section's output — and the Caputo origin x(t0)."""

    sections: np.ndarray
    origin: np.ndarray


@dataclass(frozen=True, eq=False)
class GrunwaldLetnikovState:
    """GL state: past samples of x - x(t0), newest first (..., n, m), and the origin x(t0)."""

    history: np.ndarray
    origin: np.ndarray


@overload
def initial_state(operator: FractionalOperator, x0: np.ndarray) -> FractionalState: ...
@overload
def initial_state(operator: GrunwaldLetnikov, x0: np.ndarray) -> GrunwaldLetnikovState: ...
def initial_state(
    operator: FractionalOperator | GrunwaldLetnikov, x0: np.ndarray
) -> FractionalState | GrunwaldLetnikovState:
    """Start at the current signal x0 (..., n): Caputo origin t0, output 0, no step."""
    x0 = np.asarray(x0, dtype=float)
    x0 = np.broadcast_to(x0, np.broadcast_shapes(x0.shape, operator.alpha.shape)).copy()
    if isinstance(operator, GrunwaldLetnikov):
        return GrunwaldLetnikovState(history=np.zeros(x0.shape + (1,)), origin=x0)
    return FractionalState(sections=np.zeros(x0.shape + (2 * operator.order + 2,)), origin=x0)


def step(
    operator: FractionalOperator | GrunwaldLetnikov,
    state: FractionalState | GrunwaldLetnikovState,
    x: np.ndarray,
) -> tuple[FractionalState | GrunwaldLetnikovState, np.ndarray]:
    """Take the next sample x (..., n); returns the new state and D^alpha (x - x(t0))."""
    x = np.asarray(x, dtype=float)
    origin = state.origin
    memory = state.history if isinstance(state, GrunwaldLetnikovState) else state.sections
    if x.shape != origin.shape:
        shape = np.broadcast_shapes(x.shape, origin.shape)
        x, origin = np.broadcast_to(x, shape), np.broadcast_to(origin, shape)
        memory = np.broadcast_to(memory, shape + memory.shape[-1:])
    shape = x.shape
    runs, coefficients = _operator_rows(operator, shape)
    rows = (runs, coefficients[0].shape[0])
    y = np.empty(shape)
    signal_rows = (np.ascontiguousarray(x).reshape(rows), np.ascontiguousarray(origin).reshape(rows))
    memory_rows = np.ascontiguousarray(memory).reshape(rows + memory.shape[-1:])
    if isinstance(operator, GrunwaldLetnikov):
        length = memory.shape[-1] + 1
        if operator.memory is not None:
            length = min(length, operator.memory + 1)
        alpha_rows, scale = coefficients
        history = np.empty(shape + (length,))
        _grunwald_letnikov_kernel(
            grunwald_letnikov_weights(alpha_rows, length),
            scale,
            memory_rows,
            *signal_rows,
            history.reshape(rows + (length,)),
            y.reshape(rows),
        )
        return GrunwaldLetnikovState(history=history, origin=state.origin), y
    sections = np.empty(memory.shape)
    gain, b0, b1, a1 = coefficients
    _oustaloup_kernel(gain, b0, b1, a1, memory_rows, *signal_rows, sections.reshape(memory_rows.shape), y.reshape(rows))
    return FractionalState(sections=sections, origin=state.origin), y


def _operator_rows(
    operator: FractionalOperator | GrunwaldLetnikov, shape: tuple[int, ...]
) -> tuple[int, tuple[np.ndarray, ...]]:
    """How many runs a signal of `shape` holds, and the operator's kernel coefficients, one row
    per operator: the stored rows when the signal ends in alpha's shape (the common case), else
    alpha broadcast against the signal, one operator per element."""
    alpha = operator.alpha
    lead = len(shape) - alpha.ndim
    if lead >= 0 and shape[lead:] == alpha.shape:
        return math.prod(shape[:lead]), operator.kernel_rows
    return 1, tuple(
        np.ascontiguousarray(np.broadcast_to(c.reshape(alpha.shape + c.shape[1:]), shape + c.shape[1:])).reshape(
            (-1,) + c.shape[1:]
        )
        for c in operator.kernel_rows
    )


@njit(cache=True)
def oustaloup_sample(
    gain: np.ndarray,
    b0: np.ndarray,
    b1: np.ndarray,
    a1: np.ndarray,
    sections: np.ndarray,
    new_sections: np.ndarray,
    operator: int,
    u: float,
) -> float:
    """One sample u through operator `operator`'s cascade (rows of gain (k,), b0, b1, a1
    (k, 2N+1)): reads the last sample `sections` (2N+2,), writes this one into `new_sections`
    (2N+2,), returns the output. The core of `step`, callable from other numba kernels."""
    # section j: y_j = b0_j u_j + b1_j u_j[-1] - a1_j y_j[-1], with u_0 = x, u_j = y_{j-1}; the
    # memory holds u_0[-1] .. u_2N[-1] and y_2N[-1] (= the next section's input, so one array)
    last = sections.shape[0] - 1
    for j in range(last):
        out = b0[operator, j] * u + (b1[operator, j] * sections[j] - a1[operator, j] * sections[j + 1])
        new_sections[j] = u
        u = out
    new_sections[last] = u
    y: float = gain[operator] * u
    return y


@njit(cache=True)
def _oustaloup_kernel(
    gain: np.ndarray,
    b0: np.ndarray,
    b1: np.ndarray,
    a1: np.ndarray,
    sections: np.ndarray,
    x: np.ndarray,
    origin: np.ndarray,
    new_sections: np.ndarray,
    y: np.ndarray,
) -> None:
    for r in range(x.shape[0]):
        for i in range(x.shape[1]):
            y[r, i] = oustaloup_sample(gain, b0, b1, a1, sections[r, i], new_sections[r, i], i, x[r, i] - origin[r, i])


def grunwald_letnikov_weights(alpha: np.ndarray, count: int) -> np.ndarray:
    """w_0..w_{count-1} of the GL sum, alpha.shape + (count,)."""
    alpha = np.asarray(alpha, dtype=float)
    weights = np.empty(alpha.shape + (count,))
    _grunwald_letnikov_weights_kernel(np.ascontiguousarray(alpha).reshape(-1), weights.reshape(-1, count))
    return weights


@njit(cache=True)
def _grunwald_letnikov_weights_kernel(alpha: np.ndarray, weights: np.ndarray) -> None:
    for i in range(alpha.shape[0]):
        weight = 1.0
        for j in range(weights.shape[1]):
            if j > 0:
                weight *= 1.0 - (alpha[i] + 1.0) / j  # w_j = w_{j-1} (1 - (alpha + 1)/j)
            weights[i, j] = weight


@njit(cache=True)
def _grunwald_letnikov_kernel(
    weights: np.ndarray,
    scale: np.ndarray,
    history: np.ndarray,
    x: np.ndarray,
    origin: np.ndarray,
    new_history: np.ndarray,
    y: np.ndarray,
) -> None:
    # history newest first: the new sample, then the old ones shifted by one, cut at L + 1
    for r in range(x.shape[0]):
        for i in range(x.shape[1]):
            signal = x[r, i] - origin[r, i]
            new_history[r, i, 0] = signal
            total = signal
            for j in range(1, new_history.shape[2]):
                new_history[r, i, j] = history[r, i, j - 1]
                total += weights[i, j] * history[r, i, j - 1]
            y[r, i] = scale[i] * total
