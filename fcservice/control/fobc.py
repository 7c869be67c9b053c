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

Default ``x_term="off"``, by measurement (``tests/fcservice/control/test_fobc.py``): on the
closed-loop mission (hover, 1 m step, slow circle; torque output on the plant) X = 0 tracks at
least as well as the regularised X — position RMSE 0.389 m against 0.415 m (ε = 0.1) and
0.418 m (ε = 0.01) with the tuned gains, 0.334 m against 0.335 m with the thesis gains — with
an equally smooth U, also under measurement noise. The cancellation buys nothing here, and with
a small ε it is a gain of up to 1/(2ε) on a product of errors.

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
τ_w = 0.3 s by measurement (tuned FOBC, 2 m altitude and 0.5 rad yaw error at t0): altitude
error after 15 s 0.3 mm (τ_w = 1 s: 1.7 mm, 3 s: 34 mm), largest U_z change per 250 Hz step
0.11 N; τ_w = 0.1 s and 0.03 s make that 0.87 N and 8.9 N (the fade's ẇ reaches D^q ė1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np
from numba import njit

from fcservice.control import fractional
from fcservice.control.bc import backstepping_errors, gain_row, gain_rows, input_rows, shared_gain_rows, subsystem_rows
from fcservice.control.fractional import oustaloup_sample
from fcservice.control.laws import AxisGains, GainError, gain_array
from fcservice.control.subsystems import SubsystemInputs
from fcservice.control.types import LawDiagnostics, _readable_repr, trusted_record

__all__ = ["X_TERMS", "Gains", "State", "fractional_terms", "initial_state", "step"]

#: How X of IV.8 is formed: ε-regularised, or left out.
X_TERMS: tuple[str, ...] = ("regularised", "off")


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
    q: np.ndarray = 0.3  # type: ignore[assignment]
    r: np.ndarray = 0.1  # type: ignore[assignment]
    x_term: str = "off"
    epsilon: np.ndarray = 0.1  # type: ignore[assignment]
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
    def _kernel_rows(self) -> tuple[np.ndarray, ...] | None:
        """C, Č, η1, η2, ε as the kernel's shared gain rows (``bc.shared_gain_rows``)."""
        return shared_gain_rows(self.c, self.c_check, self.eta1, self.eta2, self.epsilon)

    @cached_property
    def _step_constants(self) -> dict[float, tuple[object, ...]]:
        """Per control step dt, the constants of `operator_arguments`: (regularised, and the
        operators' gain, b0, b1, a1); filled on first use of each dt."""
        return {}

    @classmethod
    def thesis(cls) -> Gains:
        """Table IV.1, verbatim (q = 0.3, r = 0.1, N = 3): x, y C = 1.5, Č = 4, η1 = 4.5,
        η2 = 3.5; z 2.5, 3.5, 4.6, 5.2; φ, θ 5, 5.5, 4.7, 4.6; ψ 6, 5.5, 1.5, 1.5."""
        return cls(
            c=[1.5, 1.5, 2.5, 5.0, 5.0, 6.0],
            c_check=[4.0, 4.0, 3.5, 5.5, 5.5, 5.5],
            eta1=[4.5, 4.5, 4.6, 4.7, 4.7, 1.5],
            eta2=[3.5, 3.5, 5.2, 4.6, 4.6, 1.5],
        )

    @classmethod
    def tuned(cls) -> Gains:
        """Ours, for this plant at 250 Hz: BC's tuned pole placement (``bc.Gains.tuned``) with
        C lowered so that C + η1 + η2 (the first step's gain near 1 rad/s) stays near BC's C,
        and small η: the D^−r term acts as a weak integral (the Oustaloup filter's DC gain is
        ω_b^−r ≈ 2, so it reduces a constant disturbance's steady error — 0.37 m against BC's
        0.42 m with 30 % extra mass — rather than removing it) and D^q adds damping. Larger η
        (the thesis's) excite the attitude loop through the cascade. Checked in closed loop
        (hover, 1 m step, circle) and linearised at 250 Hz (spectral radius < 1).
        """
        return cls(
            c=[1.0, 1.0, 1.5, 8.0, 8.0, 2.5],
            c_check=[2.0, 2.0, 3.0, 14.0, 14.0, 4.0],
            eta1=[0.3, 0.3, 0.3, 1.0, 1.0, 0.3],
            eta2=[0.5, 0.5, 0.5, 2.0, 2.0, 0.5],
        )


@dataclass(frozen=True, eq=False, repr=False)
class State:
    """The Oustaloup state of D^q and D^−r applied to e1 and to ė1 (``fractional.FractionalState``
    over (..., 2 signals, 2 orders, n)), the Caputo origin e1(t0) (..., n) and the time since t0
    [s]; None until the first step."""

    operators: fractional.FractionalState | None = None
    origin: np.ndarray | None = None
    elapsed: float = 0.0

    __repr__ = _readable_repr


@lru_cache(maxsize=64)
def _operator(orders: tuple[tuple[float, ...], tuple[float, ...]], dt: float, band: tuple[float, float] | None, order: int) -> fractional.FractionalOperator:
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


def _advance(
    gains: Gains, state: State, inputs: SubsystemInputs, dt: float
) -> tuple[State, np.ndarray]:
    """One step of the operators and of the law: (state, [fo, fo_dot, X, U] (4, ..., n))."""
    shape = inputs.shape
    runs = math.prod(shape[:-1])
    outputs = np.empty((4,) + shape)
    state, operators = operator_arguments(gains, state, inputs, dt, runs)
    _step_kernel(
        gains.fractional_active, *(gains._kernel_rows or _gain_rows(gains, shape)), *subsystem_rows(inputs, runs),
        *operators, outputs.reshape(4, runs, shape[-1]),
    )
    return state, outputs


def operator_arguments(
    gains: Gains, state: State, inputs: SubsystemInputs, dt: float, runs: int
) -> tuple[State, tuple[object, ...]]:
    """The operators' new state and what a kernel calling `fractional_sample` takes for them:
    (regularised, origin rows, w, ẇ, gain, b0, b1, a1, sections, operator origin, new sections),
    the sections and origins as (runs, 2, 2n, …) rows. Without fractional terms the state as it
    is and empty stand-ins (of the same types: one compiled kernel)."""
    if not gains.fractional_active:
        return state, _NO_OPERATOR_ARGUMENTS
    constants = gains._step_constants.get(dt)
    if constants is None:
        operator = _operator(gains.operator_orders, float(dt), gains.band, gains.order)
        constants = gains._step_constants[dt] = (gains.x_term == "regularised", *operator.kernel_rows)
    regularised, gain, b0, b1, a1 = constants
    shape = inputs.shape
    n = shape[-1]
    if state.operators is None:
        operators = fractional.initial_state(
            _operator(gains.operator_orders, float(dt), gains.band, gains.order), np.zeros(shape[:-1] + (2, 2, n)))
        origin, elapsed = inputs.e1, 0.0
    else:
        operators, origin, elapsed = state.operators, state.origin, state.elapsed + float(dt)
    fade, fade_rate = _origin_fade(elapsed, gains.origin_fade)
    old_sections = operators.sections
    sections = np.empty(old_sections.shape)
    section_rows = (runs, 2, 2 * n, old_sections.shape[-1])
    new_state = trusted_record(
        State, operators=trusted_record(fractional.FractionalState, sections=sections, origin=operators.origin),
        origin=origin, elapsed=elapsed,
    )
    return new_state, (
        regularised, input_rows(origin, runs), fade, fade_rate, gain, b0, b1, a1,
        np.ascontiguousarray(old_sections).reshape(section_rows),
        np.ascontiguousarray(operators.origin).reshape(runs, 2, 2 * n), sections.reshape(section_rows),
    )


# what the kernels get in place of the operators when they are not run (η1 = η2 = 0)
_NO_OPERATOR_ARGUMENTS = (False, np.empty((0, 0)), 0.0, 0.0, np.empty(0), np.empty((0, 0)), np.empty((0, 0)),
                          np.empty((0, 0)), np.empty((0, 0, 0, 0)), np.empty((0, 0, 0)), np.empty((0, 0, 0, 0)))


def _gain_rows(gains: Gains, shape: tuple[int, ...]) -> list[np.ndarray]:
    """C, Č, η1, η2, ε as ``bc.gain_rows`` for gains with batch axes of their own."""
    return [gain_rows(g, shape) for g in (gains.c, gains.c_check, gains.eta1, gains.eta2, gains.epsilon)]


@njit(cache=True, inline="always")
def fractional_sample(  # type: ignore[no-untyped-def]
    r, i, eta1, eta2, signal, signal_dot, gain, b0, b1, a1, sections, fractional_origin, new_sections,
):
    """(fo, fo_dot, D^q e1, D^−r e1) of run r, subsystem i: the four operators advanced one
    sample on the operators' inputs `signal`, `signal_dot` (module notes), sections and origins
    as (runs, 2, 2n, …) rows (`operator_arguments`). For the kernels of this law and NNFOBC."""
    # operators: [signal e1 | ė1, order q (rows 0..n-1) | −r (rows n..2n−1), subsystem]
    n = sections.shape[2] // 2
    d_q_e1 = oustaloup_sample(
        gain, b0, b1, a1, sections[r, 0, i], new_sections[r, 0, i], i, signal - fractional_origin[r, 0, i],
    )
    d_r_e1 = oustaloup_sample(
        gain, b0, b1, a1, sections[r, 0, n + i], new_sections[r, 0, n + i], n + i,
        signal - fractional_origin[r, 0, n + i],
    )
    d_q_e1_dot = oustaloup_sample(
        gain, b0, b1, a1, sections[r, 1, i], new_sections[r, 1, i], i, signal_dot - fractional_origin[r, 1, i],
    )
    d_r_e1_dot = oustaloup_sample(
        gain, b0, b1, a1, sections[r, 1, n + i], new_sections[r, 1, n + i], n + i,
        signal_dot - fractional_origin[r, 1, n + i],
    )
    fo = eta1 * d_q_e1 + eta2 * d_r_e1  # IV.5
    fo_dot = eta1 * d_q_e1_dot + eta2 * d_r_e1_dot  # IV.7
    return fo, fo_dot, d_q_e1, d_r_e1


@njit(cache=True, inline="always")
def regularised_x_term(  # type: ignore[no-untyped-def]
    e1, e2, eta1, eta2, epsilon, d_q_e1, d_r_e1,
):
    """X of IV.8 with e2⁻¹ → e2/(e2² + ε²)."""
    return e2 / (e2 * e2 + epsilon * epsilon) * (eta1 * e1 * d_q_e1 + eta2 * e1 * d_r_e1)


@njit(cache=True)
def _step_kernel(  # type: ignore[no-untyped-def]
    active, c, c_check, eta1, eta2, epsilon, x1, x2, yd, yd_dot, yd_ddot, f, g,
    regularised, origin, fade, fade_rate, gain, b0, b1, a1, sections, fractional_origin, new_sections, outputs,
):
    n = outputs.shape[2]
    for r in range(outputs.shape[1]):
        rc, rc_check, re1, re2, reps = (
            gain_row(c, r), gain_row(c_check, r), gain_row(eta1, r), gain_row(eta2, r), gain_row(epsilon, r)
        )
        for i in range(n):
            fo = fo_dot = d_q_e1 = d_r_e1 = 0.0
            if active:
                # the operators' inputs with the fading Caputo origin (module notes)
                fo, fo_dot, d_q_e1, d_r_e1 = fractional_sample(
                    r, i, eta1[re1, i], eta2[re2, i],
                    yd[r, i] - x1[r, i] - origin[r, i] * fade, yd_dot[r, i] - x2[r, i] - origin[r, i] * fade_rate,
                    gain, b0, b1, a1, sections, fractional_origin, new_sections,
                )
            e1, _, e2, q_dot = backstepping_errors(
                c[rc, i], x1[r, i], x2[r, i], yd[r, i], yd_dot[r, i], yd_ddot[r, i], fo, fo_dot
            )
            x_term = 0.0
            if active and regularised:
                x_term = regularised_x_term(e1, e2, eta1[re1, i], eta2[re2, i], epsilon[reps, i], d_q_e1, d_r_e1)
            outputs[0, r, i], outputs[1, r, i], outputs[2, r, i] = fo, fo_dot, x_term
            outputs[3, r, i] = (-f[r, i] + e1 - c_check[rc_check, i] * e2 + x_term + q_dot) / g[r, i]  # IV.8
