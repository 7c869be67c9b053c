"""FOBC — fractional-order backstepping on the nominal model (IV.5–IV.13, ``controllers.md``).

Per subsystem, with e1 = y_d − x1, ė1 = ẏ_d − x2 measured and the Caputo operators D^q, D^−r
(``fractional``, Oustaloup, started on the current signal):

    Q  = ẏ_d + η1 D^q e1 + η2 D^−r e1 + C e1                                 (IV.5)
    Q̇ = ÿ_d + η1 D^q ė1 + η2 D^−r ė1 + C ė1      e2 = x2 − Q                 (IV.6–IV.7)
    U  = G⁻¹ (−F + e1 − Č e2 + X + Q̇)                                       (IV.8)
    X  = e2/(e2² + ε²) · (η1 e1 D^q e1 + η2 e1 D^−r e1)

IV.8 writes X with e2⁻¹, unbounded as e2 → 0; ε > 0 bounds it (|X| ≤ |…|/(2ε)) and ε → 0
gives IV.8 back. ``x_term="off"`` sets X = 0 and leaves the fractional terms to the
positive-realness of D^q, D^−r instead of cancelling them in V̇.

Default ``x_term="off"``: measured on the closed-loop mission, X = 0 tracks at least as well as
the regularised X, and with a small ε X is a gain of up to 1/(2ε) on a product of errors
(``docs/tuning.md``, FOBC).

The operators are built for the step dt on first use (the contract's ``initial_state`` does
not know dt) and start with an empty memory on the signals

    e1 − e1(t0) w(t),   ė1 − e1(t0) ẇ(t),   w(t) = (1 + τ) e^−τ,  τ = (t − t0)/τ_w

(τ_w = ``origin_fade``). Near t0 this is the Caputo shift of IV.3 — the operators see no step,
Q has none on a switch, and with w(t0) = 1, ẇ(t0) = 0 the fade adds no step either — and the pair
is a signal and its exact derivative, so Q̇ is dQ/dt (an LTI filter commutes with d/dt on a
signal that starts at 0). Once w has died out the operators act on e1 itself, so the origin
leaves no lasting trace. With a fixed origin it would: D^−r(e1 − e1(t0)) is an integral of
−e1(t0), which pulls e1 back towards e1(t0) (with the Oustaloup filter's DC gain ω_b^−r ≈ 2 a
fixed fraction of the initial error stayed for ever: 0.69 m of a 2 m altitude step with the
tuned NNFOBC), and D^q of that step has a t^−q tail (still ≈ 0.34 e1(t0) after 15 s). On e1
itself the operators' finite DC gains (ω_b^α, ``fractional``) act as proportional terms at
steady state and leave no offset (``tests/fcservice/control/test_fractional_steady_state.py``).
τ_w = 0.3 s by measurement (``docs/tuning.md``, FOBC).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import numpy as np
from numba import njit

from fcservice.control import fractional
from fcservice.control.bc import backstepping_bracket, backstepping_errors
from fcservice.control.fractional import oustaloup_sample
from fcservice.control.kernel_arrays import gain_layout, gain_stack, gains_for, input_flats, output
from fcservice.control.laws import AxisGains, GainError, gain_array
from fcservice.control.subsystems import SubsystemInputs
from fcservice.control.types import LawDiagnostics, _readable_repr, trusted_record
from fcservice.control.vehicle import NominalVehicle

__all__ = ["X_TERMS", "Gains", "State", "fractional_terms", "initial_state", "step"]

#: How X of IV.8 is formed: ε-regularised, or left out.
X_TERMS: tuple[str, ...] = ("regularised", "off")


#: The per-subsystem gains the kernels read, by name (``kernel_arrays.gain_layout``): the one list.
_GAINS = gain_layout("c", "c_check", "eta1", "eta2", "epsilon")


@dataclass(frozen=True, eq=False, repr=False)
class Gains(AxisGains):
    """Per-subsystem gains, arrays (n,) in AXES order (scalars broadcast to all six).

    c, c_check: backstepping gains C, Č; eta1, eta2: weights η1, η2 of D^q e1, D^−r e1; q, r: the
    orders (0 < q, r < 1); x_term: ``"regularised"`` or ``"off"``; epsilon: ε of X [unit of e2];
    band (ω_b, ω_h) [rad/s] and order N of the Oustaloup approximation (None: ``fractional``'s
    defaults); origin_fade τ_w [s]: how fast the Caputo origin e1(t0) fades out of the
    operators' input (module notes).
    """

    c: np.ndarray
    c_check: np.ndarray
    eta1: np.ndarray
    eta2: np.ndarray
    q: np.ndarray = field(default_factory=lambda: np.array(0.3))
    r: np.ndarray = field(default_factory=lambda: np.array(0.1))
    x_term: str = "off"
    epsilon: np.ndarray = field(default_factory=lambda: np.array(0.1))
    band: tuple[float, float] | None = None
    order: int = fractional.DEFAULT_ORDER
    origin_fade: float = 0.3

    def __post_init__(self) -> None:
        fade = self.origin_fade
        if isinstance(fade, bool) or not (isinstance(fade, (int, float)) and math.isfinite(fade) and fade > 0.0):
            raise GainError(f"origin_fade must be a finite time > 0 s, got {self.origin_fade!r}")
        for name in ("c", "c_check", "epsilon", "q", "r"):
            object.__setattr__(self, name, gain_array(name, getattr(self, name)))
        for name in ("eta1", "eta2"):
            object.__setattr__(self, name, gain_array(name, getattr(self, name), positive=False))
        if np.any(self.q >= 1.0) or np.any(self.r >= 1.0):
            raise GainError(f"the orders q, r must lie in (0, 1), got q={self.q}, r={self.r}")
        if self.x_term not in X_TERMS:
            raise GainError(f"x_term must be one of {', '.join(X_TERMS)}, got {self.x_term!r}")

    # Constants of every step, derived once per gains (the fields are frozen).
    @cached_property
    def fractional_active(self) -> bool:
        """Whether any η is non-zero (with η1 = η2 = 0 the operators are not run)."""
        return bool(np.any(self.eta1) or np.any(self.eta2))

    @cached_property
    def operator_orders(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """The orders (q, −r) of the two operators, as the key of their cached filter."""
        return tuple(self.q.tolist()), tuple((-self.r).tolist())

    @cached_property
    def kernel_gains(self) -> np.ndarray:
        """C, Č, η1, η2, ε as the kernels' gain stack (``kernel_arrays.gain_stack`` in ``_GAINS``'s layout)."""
        return gain_stack(_GAINS, c=self.c, c_check=self.c_check, eta1=self.eta1, eta2=self.eta2, epsilon=self.epsilon)

    @cached_property
    def regularised(self) -> bool:
        """Whether X of IV.8 is formed (``x_term="regularised"``)."""
        return self.x_term == "regularised"

    @classmethod
    def thesis(cls, vehicle: NominalVehicle | None = None) -> Gains:
        """Table IV.1, verbatim (q = 0.3, r = 0.1, N = 3): x, y C = 1.5, Č = 4, η1 = 4.5,
        η2 = 3.5; z 2.5, 3.5, 4.6, 5.2; φ, θ 5, 5.5, 4.7, 4.6; ψ 6, 5.5, 1.5, 1.5. The same on
        any `vehicle` (rates; the law divides by the vehicle's G, as BC)."""
        return cls(
            c=np.array([1.5, 1.5, 2.5, 5.0, 5.0, 6.0]),
            c_check=np.array([4.0, 4.0, 3.5, 5.5, 5.5, 5.5]),
            eta1=np.array([4.5, 4.5, 4.6, 4.7, 4.7, 1.5]),
            eta2=np.array([3.5, 3.5, 5.2, 4.6, 4.6, 1.5]),
        )

    @classmethod
    def tuned(cls, vehicle: NominalVehicle | None = None) -> Gains:
        """Ours, for this plant at 250 Hz (the same on any `vehicle`): BC's tuned pole placement
        (``bc.Gains.tuned``) with C lowered so that C + η1 + η2 stays near BC's C, and small η
        (``docs/tuning.md``, FOBC)."""
        return cls(
            c=np.array([1.0, 1.0, 1.5, 8.0, 8.0, 2.5]),
            c_check=np.array([2.0, 2.0, 3.0, 14.0, 14.0, 4.0]),
            eta1=np.array([0.3, 0.3, 0.3, 1.0, 1.0, 0.3]),
            eta2=np.array([0.5, 0.5, 0.5, 2.0, 2.0, 0.5]),
        )


@dataclass(frozen=True, eq=False, repr=False)
class State:
    """The Oustaloup state of D^q and D^−r applied to e1 and to ė1 (``fractional.FractionalState``
    over (..., 2 signals, 2 orders, n)), the Caputo origin e1(t0) (..., n), the time since t0
    [s], and the operators' filter as built at the first step (later steps take it at their own
    interval, ``FractionalOperator.at``); None until the first step."""

    operators: fractional.FractionalState | None = None
    origin: np.ndarray | None = None
    elapsed: float = 0.0
    operator: fractional.FractionalOperator | None = None

    __repr__ = _readable_repr


@lru_cache(maxsize=64)
def _operator(  # the operators' filter for a first step dt (its band checked against dt)
    orders: tuple[tuple[float, ...], tuple[float, ...]], dt: float, band: tuple[float, float] | None, order: int
) -> fractional.FractionalOperator:
    return fractional.oustaloup(np.array(orders), dt, band, order)


def _origin_fade(elapsed: float, time_constant: float) -> tuple[float, float]:
    """w and ẇ [1/s] of the origin's fade w = (1 + τ) e^−τ, τ = elapsed / time_constant: 1 and
    flat at the start (no step in the operators' inputs), 0 and flat in the end."""
    tau = elapsed / time_constant
    decay = math.exp(-tau)
    return (1.0 + tau) * decay, -tau * decay / time_constant


def fractional_terms(
    gains: Gains, state: State, inputs: SubsystemInputs, dt: float
) -> tuple[State, np.ndarray, np.ndarray, np.ndarray]:
    """Advance the operators one sample; returns (state, fo, fo_dot, X).

    fo = η1 D^q e1 + η2 D^−r e1, fo_dot = η1 D^q ė1 + η2 D^−r ė1 (IV.5, IV.7), X of IV.8 as
    chosen by ``x_term``. With η1 = η2 = 0 nothing is computed (NNBC, and BC's limit): the terms
    are 0 and the state is returned as it is.
    """
    if not gains.fractional_active:
        zeros = np.zeros(inputs.shape)
        return state, zeros, zeros.copy(), zeros.copy()
    state, outputs = _advance(gains, state, inputs, dt)
    return state, outputs[0], outputs[1], outputs[2]


def initial_state(gains: Gains, inputs: SubsystemInputs, previous_u: np.ndarray) -> State:
    """Operators not yet started: they start at the first step from the then-current e1, ė1."""
    return State()


def step(gains: Gains, state: State, inputs: SubsystemInputs, dt: float) -> tuple[State, np.ndarray, LawDiagnostics]:
    """U = G⁻¹ (−F + e1 − Č e2 + X + Q̇) with the nominal F, G (IV.8)."""
    state, outputs = _advance(gains, state, inputs, dt)
    return state, outputs[3], LawDiagnostics(adaptive_norm=np.zeros(inputs.shape))


def _advance(gains: Gains, state: State, inputs: SubsystemInputs, dt: float) -> tuple[State, np.ndarray]:
    """One step of the operators and of the law: (state, [fo, fo_dot, X, U] (4, ..., n))."""
    shape = inputs.shape
    out, out_flat = output(4, shape)
    state, operators = operator_arguments(gains, state, inputs, dt)
    _step_kernel(
        gains.fractional_active, gains_for(gains.kernel_gains, shape), *(input_flats(inputs) + operators), out_flat
    )
    return state, out


#: What `operator_arguments` hands a kernel calling `fractional_terms_at`: regularised, Caputo
#: origin, w, ẇ, gain, b0, b1, a1, sections, operator origin, new sections.
OperatorArguments = tuple[
    bool, np.ndarray, float, float, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray
]


def operator_arguments(
    gains: Gains, state: State, inputs: SubsystemInputs, dt: float
) -> tuple[State, OperatorArguments]:
    """The operators' new state and what a kernel calling `fractional_terms_at` takes for them:
    (regularised, Caputo origin (size,), w, ẇ, gain, b0, b1, a1, sections, operator origin, new
    sections), the sections and operator origins as (runs, 2 signals, 2n operators, …). Without
    fractional terms the state as it is and empty stand-ins (of the same types: one compiled
    kernel)."""
    if not gains.fractional_active:
        return state, _NO_OPERATOR_ARGUMENTS
    shape = inputs.shape
    n = shape[-1]
    runs = math.prod(shape[:-1])
    if state.operators is None or state.origin is None or state.operator is None:  # all None before the first step
        first = _operator(gains.operator_orders, float(dt), gains.band, gains.order)
        operators = fractional.initial_state(first, np.zeros(shape[:-1] + (2, 2, n)))
        origin, elapsed, operator = inputs.e1, 0.0, first
    else:
        first = state.operator
        operators, origin, elapsed = state.operators, state.origin, state.elapsed + float(dt)
        operator = first.at(float(dt))
    gain, b0, b1, a1 = operator.kernel_rows
    fade, fade_rate = _origin_fade(elapsed, gains.origin_fade)
    old_sections = operators.sections
    sections = np.empty(old_sections.shape)
    section_rows = (runs, 2, 2 * n, old_sections.shape[-1])
    new_state = trusted_record(
        State,
        operators=trusted_record(fractional.FractionalState, sections=sections, origin=operators.origin),
        origin=origin,
        elapsed=elapsed,
        operator=first,
    )
    return new_state, (
        gains.regularised,
        origin.reshape(-1) if origin.ndim > 1 else origin,
        fade,
        fade_rate,
        gain,
        b0,
        b1,
        a1,
        np.ascontiguousarray(old_sections).reshape(section_rows),
        np.ascontiguousarray(operators.origin).reshape(runs, 2, 2 * n),
        sections.reshape(section_rows),
    )


# what the kernels get in place of the operators when they are not run (η1 = η2 = 0)
_NO_OPERATOR_ARGUMENTS: OperatorArguments = (
    False,
    np.empty(0),
    0.0,
    0.0,
    np.empty(0),
    np.empty((0, 0)),
    np.empty((0, 0)),
    np.empty((0, 0)),
    np.empty((0, 0, 0, 0)),
    np.empty((0, 0, 0)),
    np.empty((0, 0, 0, 0)),
)


@njit(cache=True, inline="always")
def fractional_terms_at(
    k: int,
    n: int,
    eta1: float,
    eta2: float,
    e1: float,
    e1_dot: float,
    origin: np.ndarray,
    fade: float,
    fade_rate: float,
    gain: np.ndarray,
    b0: np.ndarray,
    b1: np.ndarray,
    a1: np.ndarray,
    sections: np.ndarray,
    operator_origin: np.ndarray,
    new_sections: np.ndarray,
) -> tuple[float, float, float, float]:
    """(fo, fo_dot, D^q e1, D^−r e1) of element k (run k // n, subsystem k % n): the four
    operators advanced one sample on e1 − e1(t0) w and ė1 − e1(t0) ẇ (the fading Caputo origin,
    module notes); sections and operator origins as `operator_arguments` gives them. For the
    kernels of this law and NNFOBC."""
    r, i = k // n, k % n
    signal = e1 - origin[k] * fade
    signal_dot = e1_dot - origin[k] * fade_rate
    # operators: [signal e1 | ė1, operator: order q of subsystem i (row i) | −r (row n + i)]
    d_q_e1 = oustaloup_sample(
        gain, b0, b1, a1, sections[r, 0, i], new_sections[r, 0, i], i, signal - operator_origin[r, 0, i]
    )
    d_r_e1 = oustaloup_sample(
        gain, b0, b1, a1, sections[r, 0, n + i], new_sections[r, 0, n + i], n + i, signal - operator_origin[r, 0, n + i]
    )
    d_q_e1_dot = oustaloup_sample(
        gain, b0, b1, a1, sections[r, 1, i], new_sections[r, 1, i], i, signal_dot - operator_origin[r, 1, i]
    )
    d_r_e1_dot = oustaloup_sample(
        gain,
        b0,
        b1,
        a1,
        sections[r, 1, n + i],
        new_sections[r, 1, n + i],
        n + i,
        signal_dot - operator_origin[r, 1, n + i],
    )
    fo = eta1 * d_q_e1 + eta2 * d_r_e1  # IV.5
    fo_dot = eta1 * d_q_e1_dot + eta2 * d_r_e1_dot  # IV.7
    return fo, fo_dot, d_q_e1, d_r_e1


@njit(cache=True, inline="always")
def regularised_x_term(
    e1: float, e2: float, eta1: float, eta2: float, epsilon: float, d_q_e1: float, d_r_e1: float
) -> float:
    """X of IV.8 with e2⁻¹ → e2/(e2² + ε²)."""
    return e2 / (e2 * e2 + epsilon * epsilon) * (eta1 * e1 * d_q_e1 + eta2 * e1 * d_r_e1)


@njit(cache=True)
def _step_kernel(
    active: bool,
    gains: np.ndarray,
    x1: np.ndarray,
    x2: np.ndarray,
    yd: np.ndarray,
    yd_dot: np.ndarray,
    yd_ddot: np.ndarray,
    f: np.ndarray,
    g: np.ndarray,
    regularised: bool,
    origin: np.ndarray,
    fade: float,
    fade_rate: float,
    gain: np.ndarray,
    b0: np.ndarray,
    b1: np.ndarray,
    a1: np.ndarray,
    sections: np.ndarray,
    operator_origin: np.ndarray,
    new_sections: np.ndarray,
    out: np.ndarray,
) -> None:
    """Writes out (4, size): fo, fo_dot, X, U."""
    n = sections.shape[2] // 2 if active else 1
    for k in range(x1.shape[0]):
        p = gains[k % gains.shape[0]]
        fo = fo_dot = d_q_e1 = d_r_e1 = x_term = 0.0
        if active:
            fo, fo_dot, d_q_e1, d_r_e1 = fractional_terms_at(
                k,
                n,
                p[_GAINS.eta1],
                p[_GAINS.eta2],
                yd[k] - x1[k],
                yd_dot[k] - x2[k],
                origin,
                fade,
                fade_rate,
                gain,
                b0,
                b1,
                a1,
                sections,
                operator_origin,
                new_sections,
            )
        e1, e2, q_dot = backstepping_errors(p[_GAINS.c], x1[k], x2[k], yd[k], yd_dot[k], yd_ddot[k], fo, fo_dot)
        if active and regularised:
            x_term = regularised_x_term(e1, e2, p[_GAINS.eta1], p[_GAINS.eta2], p[_GAINS.epsilon], d_q_e1, d_r_e1)
        out[0, k], out[1, k], out[2, k] = fo, fo_dot, x_term
        out[3, k] = backstepping_bracket(f[k], e1, e2, p[_GAINS.c_check], x_term, q_dot) / g[k]  # IV.8
