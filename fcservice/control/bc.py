"""BC — classical backstepping on the nominal model (III.7–III.20, ``controllers.md``).

Per subsystem, with e1 = y_d − x1 and ė1 = ẏ_d − x2 measured:

    Q  = ẏ_d + C e1,   Q̇ = ÿ_d + C ė1,   e2 = x2 − Q                 (III.11, III.13)
    U  = G⁻¹ (−F + e1 − Č e2 + Q̇)                                   (III.19)

so that with the true F, G the errors obey ė1 = −C e1 − e2, ė2 = e1 − Č e2 and
V = ½(e1² + e2²) has V̇ = −C e1² − Č e2² (III.20). BC uses the nominal F, G of
``SubsystemInputs`` (never the plant's). It has no memory, so switching to it is bumpless
only through the cascade's transfer offset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numba import njit

from fcservice.control.laws import AxisGains, gain_array
from fcservice.control.subsystems import SubsystemInputs
from fcservice.control.types import LawDiagnostics

__all__ = ["Gains", "State", "initial_state", "step", "errors", "lyapunov"]


@dataclass(frozen=True, eq=False, repr=False)
class Gains(AxisGains):
    """C (first step) and Č (second step) per subsystem, arrays (n,) in AXES order."""

    c: np.ndarray
    c_check: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "c", gain_array("c", self.c))
        object.__setattr__(self, "c_check", gain_array("c_check", self.c_check))

    @cached_property
    def _kernel_rows(self) -> tuple[np.ndarray, ...] | None:
        """C, Č as the (1, n) rows of `gain_rows`, when both are (n,) (else per step)."""
        return shared_gain_rows(self.c, self.c_check)

    @classmethod
    def thesis(cls) -> Gains:
        """Table IV.1, verbatim: x, y, z C = 0.01, Č = 0.02; φ, θ 0.1, 0.3; ψ 0.2, 0.4."""
        return cls(c=[0.01, 0.01, 0.01, 0.1, 0.1, 0.2], c_check=[0.02, 0.02, 0.02, 0.3, 0.3, 0.4])

    @classmethod
    def tuned(cls) -> Gains:
        """Ours, for this plant at 250 Hz.

        Tuned by pole placement on the exact error dynamics [[−C, −1], [1, −Č]] (characteristic
        polynomial s² + (C + Č) s + C Č + 1), then checked in closed loop on the plant: position
        ω ≈ 2 rad/s (x, y: C = 1.5, Č = 2; z: 2, 3, ζ ≈ 0.9), attitude ω ≈ 12 rad/s (C = 10,
        Č = 14, both poles real), yaw ω ≈ 5 rad/s (4, 6; its torque authority is ~8 times
        smaller). The inner/outer ratio ≈ 6 keeps the cascade's time scales apart; every pole
        satisfies |λ|·dt < 0.06 at 250 Hz, far inside the discrete stability region.
        """
        return cls(c=[1.5, 1.5, 2.0, 10.0, 10.0, 4.0], c_check=[2.0, 2.0, 3.0, 14.0, 14.0, 6.0])


@dataclass(frozen=True, eq=False)
class State:
    """BC is memoryless."""


def errors(
    c: np.ndarray, inputs: SubsystemInputs, fo: np.ndarray | float = 0.0, fo_dot: np.ndarray | float = 0.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """e1, e2 and Q̇ of the backstepping family.

    Q = ẏ_d + fo + C e1 and Q̇ = ÿ_d + fo_dot + C ė1 (III.11; IV.5 with the fractional terms
    ``fo`` = η1 D^q e1 + η2 D^−r e1 and ``fo_dot`` the same operators on ė1); e2 = x2 − Q.
    """
    shape = inputs.shape
    runs = math.prod(shape[:-1])
    outputs = np.empty((3,) + shape)
    x1, x2, yd, yd_dot, yd_ddot, _, _ = subsystem_rows(inputs, runs)
    _errors_kernel(
        gain_rows(np.asarray(c, dtype=float), shape),
        x1, x2, yd, yd_dot, yd_ddot,
        *(_term_rows(term, shape, runs) for term in (fo, fo_dot)),
        outputs.reshape(3, runs, shape[-1]),
    )
    e1, e2, q_dot = outputs
    return e1, e2, q_dot


def _term_rows(term: np.ndarray | float, shape: tuple[int, ...], runs: int) -> np.ndarray:
    """fo or fo_dot of `errors` as kernel rows, broadcast to the inputs' shape."""
    term = np.asarray(term, dtype=float)
    if term.shape != shape:
        term = np.array(np.broadcast_to(term, shape))
    return input_rows(term, runs)


def lyapunov(gains: Gains, inputs: SubsystemInputs) -> np.ndarray:
    """V = ½(e1² + e2²) per subsystem (III.15)."""
    e1, e2, _ = errors(gains.c, inputs)
    return 0.5 * (e1**2 + e2**2)


def initial_state(gains: Gains, inputs: SubsystemInputs, previous_u: np.ndarray) -> State:
    """BC keeps nothing between steps."""
    return State()


def step(gains: Gains, state: State, inputs: SubsystemInputs, dt: float) -> tuple[State, np.ndarray, LawDiagnostics]:
    """U = G⁻¹ (−F + e1 − Č e2 + Q̇) with the nominal F, G (III.19)."""
    shape = inputs.shape
    runs = math.prod(shape[:-1])
    u = np.empty(shape)
    _step_kernel(
        *(gains._kernel_rows or (gain_rows(gains.c, shape), gain_rows(gains.c_check, shape))),
        *subsystem_rows(inputs, runs),
        input_rows(u, runs),
    )
    return state, u, LawDiagnostics(adaptive_norm=np.zeros(shape))


def input_rows(array: np.ndarray, runs: int) -> np.ndarray:
    """A subsystem array (..., n) as the (runs, n) rows a kernel reads: a view, C-contiguous in
    the common case (one vehicle's (n,) as (1, n), the cheapest view: this runs every step)."""
    if array.ndim == 1:
        return array[None]
    return np.ascontiguousarray(array).reshape(runs, array.shape[-1])


def subsystem_rows(inputs: SubsystemInputs, runs: int) -> tuple[np.ndarray, ...]:
    """x1, x2, yd, ẏd, ÿd, F, G as `input_rows`, in that order."""
    if inputs.x1.ndim == 1:
        return (inputs.x1[None], inputs.x2[None], inputs.yd[None], inputs.yd_dot[None], inputs.yd_ddot[None],
                inputs.f_nominal[None], inputs.g_nominal[None])
    return (input_rows(inputs.x1, runs), input_rows(inputs.x2, runs), input_rows(inputs.yd, runs),
            input_rows(inputs.yd_dot, runs), input_rows(inputs.yd_ddot, runs), input_rows(inputs.f_nominal, runs),
            input_rows(inputs.g_nominal, runs))


def shared_gain_rows(*gains: np.ndarray) -> tuple[np.ndarray, ...] | None:
    """Gains (n,) as the (1, n) rows every run shares (`gain_rows`); None if any has batch
    axes (those are broadcast against each step's inputs)."""
    if any(gain.ndim != 1 for gain in gains):
        return None
    return tuple(gain.reshape(1, -1) for gain in gains)


def gain_rows(gain: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """A gain (n,) or (..., n) as kernel rows for inputs of `shape`: (1, n) shared by every run
    (`gain_row` picks it), or (runs, n). Read-only, as `laws.gain_array` makes every gain, so
    that the kernels see one array type."""
    if gain.ndim == 1:
        return gain.reshape(1, -1)
    rows = np.ascontiguousarray(np.broadcast_to(gain, shape)).reshape(-1, shape[-1])
    rows.setflags(write=False)
    return rows


@njit(cache=True)
def gain_row(gain: np.ndarray, run: int) -> int:
    """The row of `gain_rows` that belongs to `run`."""
    return run if gain.shape[0] > 1 else 0


@njit(cache=True)
def backstepping_errors(
    c: float, x1: float, x2: float, yd: float, yd_dot: float, yd_ddot: float, fo: float, fo_dot: float
) -> tuple[float, float, float, float]:
    """(e1, ė1, e2, Q̇) of one subsystem: `errors` in scalar form, for the family's kernels."""
    e1 = yd - x1
    e1_dot = yd_dot - x2
    q = yd_dot + fo + c * e1  # III.11, IV.5
    q_dot = yd_ddot + fo_dot + c * e1_dot  # III.13, IV.6
    return e1, e1_dot, x2 - q, q_dot


@njit(cache=True)
def _errors_kernel(c, x1, x2, yd, yd_dot, yd_ddot, fo, fo_dot, outputs):  # type: ignore[no-untyped-def]
    for r in range(outputs.shape[1]):
        rc = gain_row(c, r)
        for i in range(outputs.shape[2]):
            e1, _, e2, q_dot = backstepping_errors(
                c[rc, i], x1[r, i], x2[r, i], yd[r, i], yd_dot[r, i], yd_ddot[r, i], fo[r, i], fo_dot[r, i]
            )
            outputs[0, r, i], outputs[1, r, i], outputs[2, r, i] = e1, e2, q_dot


@njit(cache=True)
def _step_kernel(c, c_check, x1, x2, yd, yd_dot, yd_ddot, f, g, u):  # type: ignore[no-untyped-def]
    for r in range(u.shape[0]):
        rc, rc_check = gain_row(c, r), gain_row(c_check, r)
        for i in range(u.shape[1]):
            e1, _, e2, q_dot = backstepping_errors(
                c[rc, i], x1[r, i], x2[r, i], yd[r, i], yd_dot[r, i], yd_ddot[r, i], 0.0, 0.0
            )
            u[r, i] = (-f[r, i] + e1 - c_check[rc_check, i] * e2 + q_dot) / g[r, i]  # III.19
