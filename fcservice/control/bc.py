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

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numba import njit

from fcservice.control.kernel_arrays import flat, gain_layout, gain_stack, gains_for, input_flats, output
from fcservice.control.laws import AxisGains, gain_array
from fcservice.control.subsystems import SubsystemInputs
from fcservice.control.types import LawDiagnostics
from fcservice.control.vehicle import NominalVehicle

__all__ = ["Gains", "State", "initial_state", "step", "errors"]


#: The per-subsystem gains the kernels read, by name (``kernel_arrays.gain_layout``): the one list.
_GAINS = gain_layout("c", "c_check")


@dataclass(frozen=True, eq=False, repr=False)
class Gains(AxisGains):
    """C (first step) and Č (second step) per subsystem, arrays (n,) in AXES order."""

    c: np.ndarray
    c_check: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "c", gain_array("c", self.c))
        object.__setattr__(self, "c_check", gain_array("c_check", self.c_check))

    @cached_property
    def kernel_gains(self) -> np.ndarray:
        """C, Č as the kernels' gain stack (``kernel_arrays.gain_stack`` in ``_GAINS``'s layout), once per gains."""
        return gain_stack(_GAINS, c=self.c, c_check=self.c_check)

    @classmethod
    def thesis(cls, vehicle: NominalVehicle | None = None) -> Gains:
        """Table IV.1, verbatim: x, y, z C = 0.01, Č = 0.02; φ, θ 0.1, 0.3; ψ 0.2, 0.4.

        `vehicle` changes nothing: C and Č are rates [1/s] and the law divides by the
        vehicle's own G, so the same numbers give the same error dynamics on any vehicle."""
        return cls(c=np.array([0.01, 0.01, 0.01, 0.1, 0.1, 0.2]), c_check=np.array([0.02, 0.02, 0.02, 0.3, 0.3, 0.4]))

    @classmethod
    def tuned(cls, vehicle: NominalVehicle | None = None) -> Gains:
        """Ours, for this plant at 250 Hz: pole placement on the exact error dynamics
        [[−C, −1], [1, −Č]] (``docs/tuning.md``, BC); like `thesis`, the same on any vehicle."""
        return cls(c=np.array([1.5, 1.5, 2.0, 10.0, 10.0, 4.0]), c_check=np.array([2.0, 2.0, 3.0, 14.0, 14.0, 6.0]))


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
    out, out_flat = output(3, shape)
    _errors_kernel(
        flat(np.asarray(c, dtype=float), shape),
        *input_flats(inputs)[:5],
        flat(np.asarray(fo, dtype=float), shape),
        flat(np.asarray(fo_dot, dtype=float), shape),
        out_flat,
    )
    e1, e2, q_dot = out
    return e1, e2, q_dot


def initial_state(gains: Gains, inputs: SubsystemInputs, previous_u: np.ndarray) -> State:
    """BC keeps nothing between steps."""
    return State()


def step(gains: Gains, state: State, inputs: SubsystemInputs, dt: float) -> tuple[State, np.ndarray, LawDiagnostics]:
    """U = G⁻¹ (−F + e1 − Č e2 + Q̇) with the nominal F, G (III.19)."""
    shape = inputs.shape
    u = np.empty(shape)
    _step_kernel(gains_for(gains.kernel_gains, shape), *input_flats(inputs), u.reshape(-1))
    return state, u, LawDiagnostics(adaptive_norm=np.zeros(shape))


# The equations of the family, one scalar helper each, shared by BC's, FOBC's and NNFOBC's kernels.


@njit(cache=True, inline="always")
def backstepping_errors(
    c: float, x1: float, x2: float, yd: float, yd_dot: float, yd_ddot: float, fo: float, fo_dot: float
) -> tuple[float, float, float]:
    """(e1, e2, Q̇) of one subsystem (III.7–III.13; IV.5–IV.7 with the fractional terms fo, fo_dot)."""
    e1 = yd - x1  # III.7
    e1_dot = yd_dot - x2  # measured: no numeric derivative
    q = yd_dot + fo + c * e1  # III.11, IV.5
    q_dot = yd_ddot + fo_dot + c * e1_dot  # III.13, IV.6
    return e1, x2 - q, q_dot


@njit(cache=True, inline="always")
def backstepping_bracket(f: float, e1: float, e2: float, c_check: float, x_term: float, q_dot: float) -> float:
    """−F + e1 − Č e2 + X + Q̇: what G U must equal (III.19, IV.8; F̂ and 1/G's regularised
    Ĝ/(Ĝ² + α) in IV.24)."""
    return -f + e1 - c_check * e2 + x_term + q_dot


@njit(cache=True)
def _errors_kernel(
    c: np.ndarray,
    x1: np.ndarray,
    x2: np.ndarray,
    yd: np.ndarray,
    yd_dot: np.ndarray,
    yd_ddot: np.ndarray,
    fo: np.ndarray,
    fo_dot: np.ndarray,
    out: np.ndarray,
) -> None:
    for k in range(x1.shape[0]):
        out[0, k], out[1, k], out[2, k] = backstepping_errors(
            c[k], x1[k], x2[k], yd[k], yd_dot[k], yd_ddot[k], fo[k], fo_dot[k]
        )


@njit(cache=True)
def _step_kernel(
    gains: np.ndarray,
    x1: np.ndarray,
    x2: np.ndarray,
    yd: np.ndarray,
    yd_dot: np.ndarray,
    yd_ddot: np.ndarray,
    f: np.ndarray,
    g: np.ndarray,
    u: np.ndarray,
) -> None:
    for k in range(x1.shape[0]):
        p = gains[k % gains.shape[0]]
        e1, e2, q_dot = backstepping_errors(p[_GAINS.c], x1[k], x2[k], yd[k], yd_dot[k], yd_ddot[k], 0.0, 0.0)
        u[k] = backstepping_bracket(f[k], e1, e2, p[_GAINS.c_check], 0.0, q_dot) / g[k]  # III.19
