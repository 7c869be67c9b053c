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

import numpy as np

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
    e1 = inputs.e1
    q = inputs.yd_dot + fo + c * e1
    q_dot = inputs.yd_ddot + fo_dot + c * inputs.e1_dot
    return e1, inputs.x2 - q, q_dot


def lyapunov(gains: Gains, inputs: SubsystemInputs) -> np.ndarray:
    """V = ½(e1² + e2²) per subsystem (III.15)."""
    e1, e2, _ = errors(gains.c, inputs)
    return 0.5 * (e1**2 + e2**2)


def initial_state(gains: Gains, inputs: SubsystemInputs, previous_u: np.ndarray) -> State:
    """BC keeps nothing between steps."""
    return State()


def step(gains: Gains, state: State, inputs: SubsystemInputs, dt: float) -> tuple[State, np.ndarray, LawDiagnostics]:
    """U = G⁻¹ (−F + e1 − Č e2 + Q̇) with the nominal F, G (III.19)."""
    e1, e2, q_dot = errors(gains.c, inputs)
    u = (-inputs.f_nominal + e1 - gains.c_check * e2 + q_dot) / inputs.g_nominal
    return state, u, LawDiagnostics(adaptive_norm=np.zeros(u.shape))
