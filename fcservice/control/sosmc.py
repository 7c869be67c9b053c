"""SOSMC — second-order sliding mode control with a PID sliding surface (III.44–III.53).

Per subsystem, with e = y_d − x1 and ė = ẏ_d − x2 measured (``controllers.md``):

    σ = k_D ė + k_P e + k_I ∫e,        s is the state of  ṡ = σ − β s,  s(0) = 0      (III.44)
    U = (1/(k_D G)) [ −β ṡ − k_D F + k_D ÿ_d + k_P ė + k_I e + k1 s + k2 sgn(ṡ) ]      (III.49, III.52)

With the true F, G this gives s̈ = −k1 s − k2 sgn(ṡ) − k_D p, so V = ½ṡ² + ½k1 s² has
V̇ = −k2|ṡ| − k_D p ṡ ≤ −|ṡ|(k2 − k_D L*) (III.53): the reaching condition is k2 > k_D L*.
The printed III.52/III.60 have −k1 s; the reaching step needs +k1 s (erratum of
``controllers.md``). F and G are the nominal ones of ``SubsystemInputs``.

sgn may be smoothed to tanh(ṡ/φ) (``boundary_layer`` φ > 0; φ = 0 is the discontinuous sgn of
the thesis): a boundary layer trades exact sliding for less chattering at a finite control rate.

Anti-windup (ours; the thesis's plant has no torque limit): where the wanted U exceeds its
limit, U is clipped, s is held (k1 s carries the compensation of a steady disturbance) and ∫e
is reset so that σ = β s, i.e. ṡ = 0 — back-calculation with an immediate tracking time. The
state then holds no more than the clipped command delivers, and the law leaves saturation on
its sliding surface, without a reaching phase. The limit is ``u_max`` (+inf, the thesis preset:
none), or, in the cascade, the U that the feasible body torque delivers (the inputs'
``u_lower``/``u_upper``, ``fcservice.control.torque``): at large angles a box on U in Euler
coordinates would bind the wrong axis. Why these choices: ``docs/tuning.md``, SOSMC.

Discretisation: e, ė and ṡ are evaluated at the sample; ∫e and s advance by forward Euler.
AFCN-CSOSMC (``afcn_csosmc``) is this law with F replaced by a learned F̂ and an adaptive k2; it
shares the equations' helpers below and the start on the surface.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any, Protocol

import numpy as np
from numba import njit

from fcservice.control.kernel_arrays import flats, gain_layout, gain_stack, gains_for, input_bounds, input_flats, output
from fcservice.control.laws import AxisGains, gain_array
from fcservice.control.subsystems import SubsystemInputs
from fcservice.control.types import LawDiagnostics, _readable_repr, trusted_record
from fcservice.control.vehicle import NominalVehicle

#: Share of the rotors' hover margin that roll and pitch may each command (yaw may use all of it).
ROLL_PITCH_SHARE = 0.25


def hover_allocation_limits(vehicle: NominalVehicle, roll_pitch_share: float = ROLL_PITCH_SHARE) -> np.ndarray:
    """The command limits u_max of the tuned presets, (6,) in AXES order [N, N, N m for φ, θ, ψ].

    At hover every rotor runs at Ω² = m g/(4 k_f); a roll (pitch) command lowers one rotor by
    U_φ/(2 k_f) and a yaw command two by U_ψ/(4 k_M) (II.15–II.16), so a single axis can use
    the margin down to Ω_min² without clipping a rotor: yaw all of it, roll and pitch
    ``roll_pitch_share`` of it (``docs/tuning.md``, SOSMC). x, y, z are +inf: the cascade limits
    tilt and thrust there.
    """
    margin = vehicle.hover_thrust / (4.0 * vehicle.k_f) - vehicle.rotor_speed_min**2
    roll_pitch = 2.0 * vehicle.k_f * roll_pitch_share * margin
    yaw = 4.0 * vehicle.k_m * margin
    return np.array([np.inf, np.inf, np.inf, roll_pitch, roll_pitch, yaw])


__all__ = [
    "Gains",
    "State",
    "SlidingDiagnostics",
    "torque_limit",
    "initial_state",
    "step",
    "hover_allocation_limits",
    "ROLL_PITCH_SHARE",
]


#: The per-subsystem gains the kernels read, by name (``kernel_arrays.gain_layout``): the one list.
_GAINS = gain_layout("beta", "k_p", "k_d", "k_i", "k1", "k2", "boundary_layer", "u_lower", "u_upper")


@dataclass(frozen=True, eq=False, repr=False)
class Gains(AxisGains):
    """Per-subsystem gains, arrays (n,) in AXES order.

    beta β [1/s] (slope of σ = ṡ + β s), k_p, k_d, k_i (the PID surface), k1 (restoring gain on s),
    k2 (switching gain, > k_D·L* for a disturbance bound L*), boundary_layer φ ≥ 0 of the smooth
    sign (0 = sgn), u_max > 0 the command limit of the anti-windup (+inf = none, the default).
    """

    beta: np.ndarray
    k_p: np.ndarray
    k_d: np.ndarray
    k_i: np.ndarray
    k1: np.ndarray
    k2: np.ndarray
    boundary_layer: np.ndarray
    u_max: np.ndarray | float = np.inf

    def __post_init__(self) -> None:
        for name in ("beta", "k_p", "k_d", "k_i", "k1", "k2"):
            object.__setattr__(self, name, gain_array(name, getattr(self, name)))
        object.__setattr__(self, "boundary_layer", gain_array("boundary_layer", self.boundary_layer, positive=False))
        object.__setattr__(self, "u_max", gain_array("u_max", self.u_max, finite=False))

    @cached_property
    def kernel_gains(self) -> np.ndarray:
        """The kernel's gain stack (``kernel_arrays.gain_stack`` in ``_GAINS``'s layout), the limit as ±u_max."""
        return gain_stack(
            _GAINS,
            beta=self.beta,
            k_p=self.k_p,
            k_d=self.k_d,
            k_i=self.k_i,
            k1=self.k1,
            k2=self.k2,
            boundary_layer=self.boundary_layer,
            u_lower=-self.u_max,
            u_upper=self.u_max,
        )

    @classmethod
    def thesis(cls, vehicle: NominalVehicle | None = None) -> Gains:
        """III.3.3 verbatim for φ, θ, ψ: β = 0.1, k_P = 0.1, k_D = 0.1, k_I = 3, k1 = 2, sgn.

        The thesis gives no fixed k2 (only AFCN-CSOSMC's adaptive one) and nothing for x, y, z.
        Ours: k2 = 1 for all six (the reaching condition k2 > k_D·L* with chapter III's largest
        disturbance L* = 6 rad/s², with margin); x, y, z use the attitude's surface gains (the
        law divides by k_D G). In the six-subsystem cascade on the plant it diverges
        (``test_thesis_presets.py``; ``docs/tuning.md``). The same on any `vehicle`: the law
        divides by k_D G, so every gain is in units of the error dynamics.
        """
        return cls(
            beta=np.array(0.1),
            k_p=np.array(0.1),
            k_d=np.array(0.1),
            k_i=np.array(3.0),
            k1=np.array(2.0),
            k2=np.array(1.0),
            boundary_layer=np.array(0.0),
        )

    @classmethod
    def tuned(cls, vehicle: NominalVehicle | None = None) -> Gains:
        """Ours, for this plant at 250 Hz: after sliding the error obeys k_D ë + k_P ė + k_I e = 0,
        placed at ω = 8 rad/s, ζ ≈ 0.8 on φ, θ (ω = 4 on ψ) with k_D = 1; the boundary layer keeps
        the rate gain k2/φ within what the motor lag allows; the command limits are
        ``hover_allocation_limits`` of `vehicle` (the only vehicle-bound numbers: the law
        divides by k_D G). How each number was chosen: ``docs/tuning.md``, SOSMC."""
        return cls(
            beta=np.array([1.0, 1.0, 1.0, 1.0, 1.0, 1.0]),
            k_p=np.array([3.5, 3.5, 3.5, 13.0, 13.0, 6.4]),
            k_d=np.array(1.0),
            k_i=np.array([0.5, 0.5, 2.0, 64.0, 64.0, 16.0]),
            k1=np.array([1.0, 1.0, 4.0, 4.0, 4.0, 4.0]),
            k2=np.array([3.0, 3.0, 6.0, 10.0, 10.0, 10.0]),
            boundary_layer=np.array([1.2, 1.2, 2.4, 1.0, 1.0, 1.0]),
            u_max=hover_allocation_limits(vehicle if vehicle is not None else NominalVehicle()),
        )


@dataclass(frozen=True, eq=False, repr=False)
class State:
    """integral_e = ∫e (…, n) and the sliding state s (…, n) of ṡ = σ − β s."""

    integral_e: np.ndarray
    s: np.ndarray

    __repr__ = _readable_repr


@dataclass(frozen=True, eq=False, repr=False)
class SlidingDiagnostics(LawDiagnostics):
    """LawDiagnostics plus s_dot (…, n), the sliding rate ṡ, and k2 (…, n), the switching gain used."""

    s_dot: np.ndarray
    k2: np.ndarray

    __repr__ = _readable_repr


class SurfaceGains(Protocol):
    """The sliding surface's gains k_P, k_D, k_I (SOSMC's and AFCN-CSOSMC's)."""

    @property
    def k_p(self) -> np.ndarray: ...

    @property
    def k_d(self) -> np.ndarray: ...

    @property
    def k_i(self) -> np.ndarray: ...


def initial_state(gains: SurfaceGains, inputs: SubsystemInputs, previous_u: np.ndarray) -> State:
    """Start from the current state on the sliding surface: s = 0 and ∫e chosen so that
    σ = k_D ė + k_P e + k_I ∫e = 0, hence ṡ = 0 and there is no reaching phase (III.44).

    The first U is then the equivalent control III.49 of the current state (the switching term
    is 0 at ṡ = 0), close to ``previous_u`` when the previous law was tracking; the cascade's
    cross-fade covers the rest (why not carry ``previous_u`` in s: ``docs/tuning.md``, SOSMC).
    AFCN-CSOSMC starts its surface the same way (its gains have β, k_P, k_D, k_I too)."""
    integral_e = -(gains.k_d * inputs.e1_dot + gains.k_p * inputs.e1) / gains.k_i
    return State(integral_e=integral_e, s=np.zeros(inputs.shape))


def torque_limit(gains: Any, vehicle: NominalVehicle) -> np.ndarray | None:
    """The body-torque box [N m] that the φ, θ, ψ gains' u_max stands for, [l, l, 1]·u_max (the
    cascade enforces it on the torque, see ``fcservice.control.torque``); None when u_max is off.
    `gains`: the three attitude subsystems' (SOSMC's or AFCN-CSOSMC's, which share u_max)."""
    u_max = np.asarray(gains.u_max, dtype=float)
    if not np.any(np.isfinite(u_max)):
        return None
    box: np.ndarray = np.minimum(u_max * np.array([vehicle.arm, vehicle.arm, 1.0]), vehicle.torque_max)
    return box


def step(
    gains: Gains, state: State, inputs: SubsystemInputs, dt: float
) -> tuple[State, np.ndarray, SlidingDiagnostics]:
    """One sample of III.44, III.49 + III.52 (with +k1 s) on the nominal F, G, with the
    anti-windup (one kernel call)."""
    shape = inputs.shape
    integral_e, s = flats(shape, state.integral_e, state.s)
    out, out_flat = output(4, shape)
    _step_kernel(
        gains_for(gains.kernel_gains, shape),
        *input_flats(inputs),
        *input_bounds(inputs),
        integral_e,
        s,
        float(dt),
        out_flat,
    )
    integral_e, s, u, s_dot = out
    return (
        trusted_record(State, integral_e=integral_e, s=s),
        u,
        trusted_record(
            SlidingDiagnostics,
            adaptive_norm=np.zeros(shape),
            s_dot=s_dot,
            k2=gains.k2 if gains.k2.shape == shape else np.broadcast_to(gains.k2, shape),
        ),
    )


# The equations, one scalar helper each, shared with AFCN-CSOSMC's kernel (and NNFOBC's sign).


@njit(cache=True, inline="always")
def smooth_sign(value: float, boundary_layer: float) -> float:
    """tanh(value/φ) where φ > 0, sgn(value) where φ = 0."""
    if boundary_layer > 0.0:
        return math.tanh(value / boundary_layer)
    sign: float = np.sign(value)
    return sign


@njit(cache=True, inline="always")
def sliding_rate(
    beta: float, k_p: float, k_d: float, k_i: float, e: float, e_dot: float, integral_e: float, s: float
) -> float:
    """ṡ = σ − β s, σ = k_D ė + k_P e + k_I ∫e (III.44)."""
    return k_d * e_dot + k_p * e + k_i * integral_e - beta * s


@njit(cache=True, inline="always")
def sliding_control(
    beta: float,
    k_p: float,
    k_d: float,
    k_i: float,
    k1: float,
    f: float,
    switching: float,
    s: float,
    s_dot: float,
    yd_ddot: float,
    e: float,
    e_dot: float,
    g: float,
) -> float:
    """U = (1/(k_D G)) [−β ṡ − k_D F + k_D ÿ_d + k_P ė + k_I e + k1 s + switching] (III.49 +
    III.52, with +k1 s: III.60 corrected); switching = k2 sgn(ṡ), F nominal or learned."""
    bracket = -beta * s_dot - k_d * f + k_d * yd_ddot + k_p * e_dot + k_i * e + k1 * s + switching
    return bracket / (k_d * g)


@njit(cache=True, inline="always")
def clipped_command(u: float, lower: float, upper: float) -> float:
    """U within [lower, upper]."""
    return min(max(u, lower), upper)


@njit(cache=True, inline="always")
def advanced_surface(
    beta: float,
    k_p: float,
    k_d: float,
    k_i: float,
    integral_e: float,
    s: float,
    s_dot: float,
    e: float,
    e_dot: float,
    clipped: bool,
    dt: float,
) -> tuple[float, float]:
    """(∫e, s) one step on: forward Euler while U is free; while it is clipped (the anti-windup)
    s holds and ∫e is set so that σ = β s, i.e. ṡ = 0 (III.44)."""
    if clipped:
        return (beta * s - k_d * e_dot - k_p * e) / k_i, s
    return integral_e + e * dt, s + s_dot * dt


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
    bounded: bool,
    u_lower: np.ndarray,
    u_upper: np.ndarray,
    integral_e: np.ndarray,
    s: np.ndarray,
    dt: float,
    out: np.ndarray,
) -> None:
    """Writes out (4, size): ∫e, s, U, ṡ."""
    for k in range(x1.shape[0]):
        p = gains[k % gains.shape[0]]
        e = yd[k] - x1[k]
        e_dot = yd_dot[k] - x2[k]
        s_dot = sliding_rate(
            p[_GAINS.beta], p[_GAINS.k_p], p[_GAINS.k_d], p[_GAINS.k_i], e, e_dot, integral_e[k], s[k]
        )  # III.44
        switching = p[_GAINS.k2] * smooth_sign(s_dot, p[_GAINS.boundary_layer])
        u_wanted = sliding_control(
            p[_GAINS.beta],
            p[_GAINS.k_p],
            p[_GAINS.k_d],
            p[_GAINS.k_i],
            p[_GAINS.k1],
            f[k],
            switching,
            s[k],
            s_dot,
            yd_ddot[k],
            e,
            e_dot,
            g[k],
        )  # III.60
        u = clipped_command(
            u_wanted, u_lower[k] if bounded else p[_GAINS.u_lower], u_upper[k] if bounded else p[_GAINS.u_upper]
        )
        out[0, k], out[1, k] = advanced_surface(
            p[_GAINS.beta],
            p[_GAINS.k_p],
            p[_GAINS.k_d],
            p[_GAINS.k_i],
            integral_e[k],
            s[k],
            s_dot,
            e,
            e_dot,
            u != u_wanted,
            dt,
        )
        out[2, k] = u
        out[3, k] = s_dot
