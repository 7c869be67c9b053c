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

Anti-windup (ours; the thesis's plant has no torque limit). ∫e and s are integrators, and
the rotors saturate: with 1 rad steps on φ, θ, ψ at once (iii-step) the tuned preset without
it asked up to 19 N on roll and pitch (one axis alone gets 3.1 N at hover thrust), the rotors
were clipped 93 % of the time, s wound up to ~100 and the run diverged after 3 s (pitch swung through the Euler singularity at π/2).
Freezing ∫e and s while U is over a limit (conditional integration) was not enough: the ∫e
that starts the law on the surface (``initial_state``) then survives the saturated transient
and kicks the loop the other way at the end of the step (iii-step RMSE 1.96 rad over 25 s,
φ = 0.5).
So, where the wanted U exceeds ``u_max``: U is clipped, s is held (k1 s carries the
compensation of a steady disturbance) and ∫e is reset so that σ = β s, i.e. ṡ = 0 — the
limit of back-calculation with an immediate tracking time (``limited_advance``). The state
then holds no more than the clipped command delivers, and the law leaves saturation on its
sliding surface, without a reaching phase. The limit is only exact if it is the torque the
rotors actually give, hence the tuned u_max of ``hover_allocation_limits`` (what one axis gets
at hover thrust without clipping a rotor) instead of ``NominalVehicle.torque_max``, which the
rotors cannot give at hover thrust (iii-step RMSE 1.49 rad with it at φ = 0.5, rotors clipped
67 % of the time, errors through ±π). u_max = +inf (the thesis preset) is the law without it.

In the cascade the limit is on the body torque, not a box on U: at φ = θ = 1 rad the laws' U
(Euler coordinates) maps to torque through a matrix that couples the axes strongly, so the box
bound the wrong axis there — with 6 rad/s² on every axis and I +30 % yaw was held at its limit
while it needed less torque than that, and iii-step diverged at 29 s. The cascade
(``fcservice.control.torque``) maps U to torque exactly, limits the torque to what the rotors
give at the commanded thrust (roll and pitch within ``u_max``·[l, l], yaw within u_max and the
margin left), and passes the U that torque delivers back as the inputs' ``u_lower``/``u_upper``,
which ``limited_advance`` then clips to; iii-step now holds over 60 s (rotation RMSE 0.23 rad).

Discretisation: e, ė and ṡ are evaluated at the sample; ∫e and s advance by forward Euler.
AFCN-CSOSMC (``afcn_csosmc``) is this law with F replaced by a learned F̂ and an adaptive k2,
so the surface, the control and the start on the surface below are shared with it.

Computation: ``step`` is one numba kernel over the runs and subsystems, in scalar code. The
element-wise equations are numba ufuncs, called on scalars by the kernels (this law's and
AFCN-CSOSMC's) and on arrays by the public ``sliding_rate``, ``sliding_control``,
``limited_advance`` and ``smooth_sign``, so each is written once.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
from numba import njit, vectorize

from fcservice.control.kernel_arrays import flats, gain_rows, input_flats, output, stacked_gains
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
    the margin down to Ω_min² without clipping a rotor. Yaw may use all of it (0.149 N m: its
    authority is the smallest, and chapter III's 6 rad/s² with I_z +30 % alone needs 0.101 N m);
    roll and pitch ``roll_pitch_share`` of it (0.77 N, 24 rad/s², four times the disturbance).
    ``torque_max`` (one rotor pair at Ω_max, the other stopped) is no limit to wind up against:
    it needs twice the hover thrust, and on all three axes at once the rotors clip far below
    it. x, y, z are +inf: the cascade limits tilt and thrust there.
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
    "smooth_sign",
    "sliding_rate",
    "sliding_control",
    "on_surface",
    "limited_advance",
    "hover_allocation_limits",
    "ROLL_PITCH_SHARE",
]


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
        object.__setattr__(
            self, "boundary_layer", gain_array("boundary_layer", self.boundary_layer, positive=False)
        )
        object.__setattr__(self, "u_max", gain_array("u_max", self.u_max, finite=False))

    @cached_property
    def _kernel_gains(self) -> tuple[np.ndarray, tuple[int, ...]]:
        """(β, k_P, k_D, k_I, k1, k2, φ, −u_max, u_max) stacked (``kernel_arrays.stacked_gains``) for
        ``_step_kernel`` (built once per gains: the fields are frozen)."""
        return stacked_gains(
            self.beta, self.k_p, self.k_d, self.k_i, self.k1, self.k2, self.boundary_layer, -self.u_max, self.u_max
        )

    @classmethod
    def thesis(cls) -> Gains:
        """III.3.3 verbatim for φ, θ, ψ: β = 0.1, k_P = 0.1, k_D = 0.1, k_I = 3, k1 = 2, sgn.

        The thesis gives no fixed k2 (only AFCN-CSOSMC's adaptive one) and nothing for x, y, z.
        Ours: k2 = 1 for all six, from the reaching condition k2 > k_D·L* with the largest
        chapter III disturbance L* = 6 rad/s² (k_D L* = 0.6), with margin. x, y, z use the same
        surface gains as the attitude: the law divides by k_D G, so its error dynamics do not
        depend on the subsystem's G. On the attitude double integrator this preset is stable
        at 250 Hz but the sgn chatters (~140 N/s, ``test_sosmc.py``); in the six-subsystem
        cascade on the plant it diverges (iv-circle, 99 % saturation; ``test_thesis_presets.py``).
        """
        return cls(beta=0.1, k_p=0.1, k_d=0.1, k_i=3.0, k1=2.0, k2=1.0, boundary_layer=0.0)

    @classmethod
    def tuned(cls) -> Gains:
        """Ours, for this plant at 250 Hz.

        After sliding (s, ṡ → 0 so σ → 0) the error obeys k_D ë + k_P ė + k_I e = 0: the
        thesis's 0.1, 0.1, 3 give ω = 5.5 rad/s with ζ = 0.09, which rings. We keep k_D = 1.
        Attitude: ω = 8 rad/s, ζ ≈ 0.8 (k_P = 13, k_I = 64), yaw ω = 4 (its torque authority is
        ~8 times smaller), β = 1, k1 = 4; k2 = 10 meets the reaching condition k2 > k_D L* for
        chapter III's 6 rad/s² step with margin for the inertia error. Near ṡ = 0 the smooth
        sign is a rate gain K = k2/φ, which the plant's 20 ms motor lag limits to about the
        PID's rate gain: φ = 1 (K = 10 /s; φ = 0.1 diverged on the plant). φ = 0.5 (K = 20)
        limit-cycles at chapter III's 1 rad attitudes (error ±0.03 rad, U ±0.5 N on roll): there
        the Euler-rate model the laws use turns the torque-to-(φ̈, θ̈, ψ̈) map by ~56°, which
        eats the phase margin, and after iii-step's disturbance onset yaw spun away (with
        φ = 0.75 too); φ = 1 holds iii-step and iii-square. The command limits are
        ``hover_allocation_limits`` (0.77 N on roll, pitch; 0.149 N m on yaw, the whole margin:
        with 0.112 N m iii-square's yaw, stepping 1 rad as the 6 rad/s² disturbance starts,
        could not brake and spun).
        Position: k2 = 3 (IV.6's 2 m/s² wind; k2 is an acceleration at k_D = 1, and 10 m/s²
        saturates the tilt at every reference step); on z k2 = 6, k_I = 2, k1 = 4, φ = 2.4, for
        a mass error (+30 % is a 2.3 m/s² deficit): the iv-circle z RMSE with m +30 %,
        I +50 % fell from 0.93 to 0.41 m. In the linear region the law is a PID on
        e with an extra state s (velocity gain K − β + k_P, position gain (K − β)k_P + k_I,
        integral gain (K − β)k_I); k_P = 3.5, k_I = 0.5, β = 1, k1 = 1, φ = 1.2 (K = 2.5) were
        chosen on a lagged double integrator for a 1 m step without overshoot, then checked in
        the cascade (1 m step settled to 7 cm in 2.25 s, 1 cm overshoot, 10 cm on a 0.5 m
        circle) and on chapter III's cases (``tests/fcservice/control/test_sosmc.py``: roll
        RMSE 0.003–0.009 rad, chattering < 0.4 N/s against ~140 N/s with the thesis's sgn;
        measured with φ = 0.5, before the anti-windup).
        """
        return cls(
            beta=[1.0, 1.0, 1.0, 1.0, 1.0, 1.0],
            k_p=[3.5, 3.5, 3.5, 13.0, 13.0, 6.4],
            k_d=1.0,
            k_i=[0.5, 0.5, 2.0, 64.0, 64.0, 16.0],
            k1=[1.0, 1.0, 4.0, 4.0, 4.0, 4.0],
            k2=[3.0, 3.0, 6.0, 10.0, 10.0, 10.0],
            boundary_layer=[1.2, 1.2, 2.4, 1.0, 1.0, 1.0],
            u_max=hover_allocation_limits(NominalVehicle()),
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


# The law element by element. Each is a ufunc: the public array functions below call it with
# broadcasting, and the kernels (``_step_kernel``, ``afcn_csosmc._step_kernel``) call it on
# scalars, so the equations are written once. Compiled lazily, cached.


@vectorize(cache=True)
def _smooth_sign(value: float, boundary_layer: float) -> float:
    if boundary_layer > 0.0:
        return np.tanh(value / boundary_layer)
    return np.sign(value)


@vectorize(cache=True)
def _sliding_rate(beta: float, k_p: float, k_d: float, k_i: float, e: float, e_dot: float, integral_e: float,
                  s: float) -> float:
    return k_d * e_dot + k_p * e + k_i * integral_e - beta * s  # ṡ = σ − β s (III.44)


@vectorize(cache=True)
def _sliding_control(beta: float, k_p: float, k_d: float, k_i: float, k1: float, f: float, switching: float,
                     s: float, s_dot: float, yd_ddot: float, e: float, e_dot: float, g: float) -> float:
    # III.49 + III.52 with +k1 s (III.60, corrected)
    bracket = -beta * s_dot - k_d * f + k_d * yd_ddot + k_p * e_dot + k_i * e + k1 * s + switching
    return bracket / (k_d * g)


@vectorize(cache=True)
def _clip(value: float, lower: float, upper: float) -> float:
    return min(max(value, lower), upper)


@vectorize(cache=True)
def _advanced_integral(beta: float, k_p: float, k_d: float, k_i: float, integral_e: float, s: float, e: float,
                       e_dot: float, clipped: bool, dt: float) -> float:
    if clipped:  # σ = β s, i.e. ṡ = 0 (III.44)
        return (beta * s - k_d * e_dot - k_p * e) / k_i
    return integral_e + e * dt


@vectorize(cache=True)
def _advanced_s(s: float, s_dot: float, clipped: bool, dt: float) -> float:
    return s if clipped else s + s_dot * dt


def smooth_sign(value: np.ndarray, boundary_layer: np.ndarray) -> np.ndarray:
    """tanh(value/φ) where φ > 0, sgn(value) where φ = 0 (element-wise)."""
    return _smooth_sign(np.asarray(value, dtype=float), np.asarray(boundary_layer, dtype=float))


def sliding_rate(
    beta: np.ndarray, k_p: np.ndarray, k_d: np.ndarray, k_i: np.ndarray, state: State, inputs: SubsystemInputs
) -> np.ndarray:
    """ṡ = σ − β s with σ = k_D ė + k_P e + k_I ∫e (III.44)."""
    return _sliding_rate(beta, k_p, k_d, k_i, inputs.e1, inputs.e1_dot, state.integral_e, state.s)


def sliding_control(
    beta: np.ndarray,
    k_p: np.ndarray,
    k_d: np.ndarray,
    k_i: np.ndarray,
    k1: np.ndarray,
    f: np.ndarray,
    switching: np.ndarray,
    s: np.ndarray,
    s_dot: np.ndarray,
    inputs: SubsystemInputs,
) -> np.ndarray:
    """U = (1/(k_D G)) [−β ṡ − k_D F + k_D ÿ_d + k_P ė + k_I e + k1 s + switching] (III.60, corrected).

    ``switching`` is k2 sgn(ṡ) (or its smooth version); F is the nominal or the learned one.
    """
    return _sliding_control(beta, k_p, k_d, k_i, k1, f, switching, s, s_dot, inputs.yd_ddot, inputs.e1,
                            inputs.e1_dot, inputs.g_nominal)


def on_surface(beta: np.ndarray, k_p: np.ndarray, k_d: np.ndarray, k_i: np.ndarray, inputs: SubsystemInputs) -> State:
    """The (∫e, s) that put the current state on the sliding surface: s = 0 and ∫e chosen so
    that σ = k_D ė + k_P e + k_I ∫e = 0, hence ṡ = 0 and there is no reaching phase (III.44)."""
    integral_e = -(k_d * inputs.e1_dot + k_p * inputs.e1) / k_i
    return State(integral_e=integral_e, s=np.zeros(inputs.shape))


def initial_state(gains: Gains, inputs: SubsystemInputs, previous_u: np.ndarray) -> State:
    """Start from the current state on the sliding surface (``on_surface``).

    The first U is then the equivalent control III.49 of the current state (the switching term
    is 0 at ṡ = 0), close to ``previous_u`` when the previous law was tracking; the cascade's
    cross-fade covers the rest. Carrying ``previous_u`` in s instead (k1 s = k_D G u_prev − …)
    makes the first U exact but stores the whole mismatch in s: from a 1 rad error it gives
    s ≈ −k_I/k1 = −16 with the tuned gains, and the ensuing s transient saturates the rotors and
    winds up ∫e on the plant. The thesis's own start, s = 0 and ∫e = 0, begins with a reaching
    phase from σ = k_D ė + k_P e.
    """
    return on_surface(gains.beta, gains.k_p, gains.k_d, gains.k_i, inputs)


def torque_limit(gains: Any, vehicle: NominalVehicle) -> np.ndarray | None:
    """The body-torque box [N m] that the φ, θ, ψ gains' u_max stands for, [l, l, 1]·u_max (the
    cascade enforces it on the torque, see ``fcservice.control.torque``); None when u_max is off.
    `gains`: the three attitude subsystems' (SOSMC's or AFCN-CSOSMC's, which share u_max)."""
    u_max = np.asarray(gains.u_max, dtype=float)
    if not np.any(np.isfinite(u_max)):
        return None
    return np.minimum(u_max * np.array([vehicle.arm, vehicle.arm, 1.0]), vehicle.torque_max)


def limited_advance(
    beta: np.ndarray,
    k_p: np.ndarray,
    k_d: np.ndarray,
    k_i: np.ndarray,
    u_max: np.ndarray,
    state: State,
    s_dot: np.ndarray,
    u_wanted: np.ndarray,
    inputs: SubsystemInputs,
    dt: float,
) -> tuple[State, np.ndarray, np.ndarray]:
    """The command clipped to ±u_max (or to the inputs' u_lower, u_upper where the caller gives
    them), and the surface states advanced with anti-windup.

    Where U is within its limit, ∫e and s advance by forward Euler. Where it is clipped, s is
    held (k1 s is the law's memory of a steady disturbance) and ∫e is recomputed so that
    σ = β s, i.e. ṡ = 0 (III.44): back-calculation in its limit of immediate tracking. The
    state then never holds more than the clipped command can deliver, and the first unclipped
    sample continues on the surface instead of discharging a wound-up ∫e or s.
    Returns (new state, U, clipped).
    """
    if inputs.u_lower is None:
        u = _clip(u_wanted, -u_max, u_max)
    else:
        u = _clip(u_wanted, inputs.u_lower, inputs.u_upper)
    clipped = u != u_wanted
    new_state = State(
        integral_e=_advanced_integral(beta, k_p, k_d, k_i, state.integral_e, state.s, inputs.e1, inputs.e1_dot,
                                      clipped, float(dt)),
        s=_advanced_s(state.s, s_dot, clipped, float(dt)),
    )
    return new_state, u, clipped


@njit(cache=True)
def _step_kernel(gains: np.ndarray, x1: np.ndarray, x2: np.ndarray, yd: np.ndarray, yd_dot: np.ndarray,
                 yd_ddot: np.ndarray, f: np.ndarray, g: np.ndarray, u_lower: np.ndarray, u_upper: np.ndarray,
                 integral_e: np.ndarray, s: np.ndarray, n: int, dt: float, out: np.ndarray) -> None:
    """``step`` on flat (runs·n) arrays; gains (9, n or runs·n) as ``Gains._kernel_gains``,
    bounds (n or runs·n). Writes out (5, runs·n): ∫e, s, U, ṡ, k2."""
    size = x1.shape[0]
    per_run_gains = gains.shape[1] > n
    per_run_bounds = u_lower.shape[0] > n
    for k in range(size):
        j = k if per_run_gains else k % n
        b = k if per_run_bounds else k % n
        beta, k_p, k_d, k_i = gains[0, j], gains[1, j], gains[2, j], gains[3, j]
        k1, k2, layer = gains[4, j], gains[5, j], gains[6, j]
        e = yd[k] - x1[k]
        e_dot = yd_dot[k] - x2[k]
        s_dot = _sliding_rate(beta, k_p, k_d, k_i, e, e_dot, integral_e[k], s[k])
        switching = k2 * _smooth_sign(s_dot, layer)
        u_wanted = _sliding_control(beta, k_p, k_d, k_i, k1, f[k], switching, s[k], s_dot, yd_ddot[k], e, e_dot, g[k])
        u = _clip(u_wanted, u_lower[b], u_upper[b])
        clipped = u != u_wanted  # the anti-windup of ``limited_advance``
        out[0, k] = _advanced_integral(beta, k_p, k_d, k_i, integral_e[k], s[k], e, e_dot, clipped, dt)
        out[1, k] = _advanced_s(s[k], s_dot, clipped, dt)
        out[2, k] = u
        out[3, k] = s_dot
        out[4, k] = k2


def step(gains: Gains, state: State, inputs: SubsystemInputs, dt: float) -> tuple[State, np.ndarray, SlidingDiagnostics]:
    """One sample of III.44, III.49 + III.52 (with +k1 s) on the nominal F, G, with the
    anti-windup of ``limited_advance`` (one kernel call: ``sliding_rate``, ``sliding_control``
    and ``limited_advance`` element by element)."""
    shape = inputs.shape
    stacked = gain_rows(gains._kernel_gains, shape)
    if inputs.u_lower is None:
        u_lower, u_upper = stacked[7], stacked[8]
    else:
        u_lower, u_upper = flats(shape, inputs.u_lower, inputs.u_upper)
    integral_e, s = flats(shape, state.integral_e, state.s)
    out, out_flat = output(5, shape)
    _step_kernel(stacked, *input_flats(inputs), u_lower, u_upper, integral_e, s, shape[-1], float(dt), out_flat)
    integral_e, s, u, s_dot, k2 = out
    return (trusted_record(State, integral_e=integral_e, s=s), u,
            trusted_record(SlidingDiagnostics, adaptive_norm=np.zeros(shape), s_dot=s_dot, k2=k2))
