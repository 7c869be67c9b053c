"""AFCN-CSOSMC — SOSMC with an adaptive fuzzy-Chebyshev network for F (III.54–III.62).

The control is SOSMC's (``sosmc``, III.60 with the corrected +k1 s) with the learned F̂ in place
of F and an adaptive switching gain k̂2; G is the nominal one (the thesis learns F only):

    F̂  = F_prior + π̂ᵀ ξ(x)                                                      (III.54)
    ξ  = [fuzzy basis: 5 Gaussian sets on x1 × 5 on x2, normalised product (III.56) ;
          Chebyshev T_0..T_L of x1 and of x2, inputs scaled to [−1, 1] (III.57–III.58)]
    π̂̇ = −α k_D ṡ ξ  [− α σ_π π̂]                                                 (III.61, sign corrected)
    k̂̇2 = δ |ṡ|                                                                  (III.62)

With V = ½ṡ² + ½k1 s² + π̃ᵀπ̃/(2α) + k̃2²/(2δ), π̃ = π* − π̂, these give
V̇ = −k2|ṡ| − k_D(ε + p)ṡ (the printed +α drops a sign: the law must lower F̂ while the error is
positive). F_prior is the nominal F times ``nominal_prior`` (0 in the thesis for φ, θ, ψ: the
network learns all of F; 1 where F is known to be large, as gravity on z). Without it the
network starts from F̂ = 0 and z falls until π̂ has learned −g.

Guards (ours, each switchable off): ‖π̂‖ ≤ ``pi_max`` by radial projection and k̂2 ≤
``k2_max`` (None = off), and the leakage σ_π (0 = off). Without leakage F̂ and s share a
neutral direction (s̈ = −k1 s − k2 sgn(ṡ) + k_D(F̂ − F) with F̂̇ ∝ −ṡ has a continuum of
equilibria k1 s = k_D(F̂ − F)); a small σ_π makes it decay. The thesis's pure integrators grow
without bound under measurement noise (k̂̇2 ≥ 0 always); the tests show it. Discretisation:
forward Euler, as in ``sosmc``.

Anti-windup: SOSMC's (``sosmc.advanced_surface``, the same ``u_max``), and while U is clipped
π̂ and k̂2 hold too: ṡ then measures the torque the rotors cannot give, not a model error
(``docs/tuning.md``, AFCN-CSOSMC).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numba import njit

from fcservice.control import sosmc
from fcservice.control.chebyshev import chebyshev_row, chebyshev_terms
from fcservice.control.fuzzy import (
    MembershipArgs,
    MembershipFunctions,
    log_membership_row,
    product_basis,
    product_basis_row,
)
from fcservice.control.kernel_arrays import (
    flat_rows,
    flats,
    gain_layout,
    gain_stack,
    gains_for,
    input_bounds,
    input_flats,
    output,
)
from fcservice.control.laws import AxisGains, GainError, gain_array
from fcservice.control.rbf import network_output
from fcservice.control.sosmc import (
    advanced_surface,
    clipped_command,
    sliding_control,
    sliding_rate,
    smooth_sign,
)
from fcservice.control.subsystems import SubsystemInputs
from fcservice.control.types import _readable_repr, trusted_record
from fcservice.control.vehicle import NominalVehicle

__all__ = ["Gains", "State", "initial_state", "step", "regressor", "estimate_f", "torque_limit"]

#: SOSMC's: the same u_max, the same meaning.
torque_limit = sosmc.torque_limit


def _optional_bound(name: str, value: object) -> np.ndarray | None:
    return None if value is None else gain_array(name, value)


#: The per-subsystem gains the kernels read, by name (``kernel_arrays.gain_layout``): the one list.
_GAINS = gain_layout(
    "beta",
    "k_p",
    "k_d",
    "k_i",
    "k1",
    "boundary_layer",
    "alpha",
    "delta",
    "nominal_prior",
    "x1_scale",
    "x2_scale",
    "leakage",
    "pi_max",
    "k2_max",
    "u_lower",
    "u_upper",
)


@dataclass(frozen=True, eq=False, repr=False)
class Gains(AxisGains):
    """Per-subsystem arrays (n,) in AXES order, plus the network's shape.

    SOSMC's beta, k_p, k_d, k_i, k1, boundary_layer (see ``sosmc.Gains``); alpha α (π̂ rate),
    delta δ (k̂2 rate), k2_initial (k̂2 at start, ≥ 0), nominal_prior (0..1: how much of the
    nominal F is F̂'s prior), x1_scale, x2_scale (Chebyshev input scaling: x/scale is clipped to
    [−1, 1]), leakage σ_π ≥ 0 (σ-modification of III.61, 0 = off), pi_max, k2_max (guards,
    None = off), u_max (the anti-windup's command limit, +inf = none). Scalars:
    chebyshev_order L, membership (the fuzzy sets, the same on x1 and x2).
    """

    beta: np.ndarray
    k_p: np.ndarray
    k_d: np.ndarray
    k_i: np.ndarray
    k1: np.ndarray
    boundary_layer: np.ndarray
    alpha: np.ndarray
    delta: np.ndarray
    k2_initial: np.ndarray
    nominal_prior: np.ndarray
    x1_scale: np.ndarray
    x2_scale: np.ndarray
    leakage: np.ndarray | float = 0.0
    pi_max: np.ndarray | None = None
    k2_max: np.ndarray | None = None
    u_max: np.ndarray | float = np.inf
    chebyshev_order: int = 3
    membership: MembershipFunctions = field(default_factory=MembershipFunctions.gaussian)

    def __post_init__(self) -> None:
        for name in ("beta", "k_p", "k_d", "k_i", "k1", "alpha", "delta", "x1_scale", "x2_scale"):
            object.__setattr__(self, name, gain_array(name, getattr(self, name)))
        for name in ("boundary_layer", "k2_initial", "nominal_prior", "leakage"):
            object.__setattr__(self, name, gain_array(name, getattr(self, name), positive=False))
        for name in ("pi_max", "k2_max"):
            object.__setattr__(self, name, _optional_bound(name, getattr(self, name)))
        object.__setattr__(self, "u_max", gain_array("u_max", self.u_max, finite=False))
        order = self.chebyshev_order
        if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or order < 0:
            raise GainError(f"chebyshev_order must be an integer >= 0, got {order!r}")

    @classmethod
    def thesis(cls, vehicle: NominalVehicle | None = None) -> Gains:
        """III.3.3 verbatim for φ, θ, ψ: β = 0.1, k_P = 0.1, k_D = 0.1, k_I = 3, k1 = 2, δ = 2,
        α = 2, sgn; 5 Gaussian sets per input, centres linspace(−3, 3, 5), std 0.034.

        Not in the thesis, ours: the same values for x, y, z (the law divides by k_D G); k̂2(0) = 0;
        L = 3; Chebyshev scales π rad and 10 rad/s (attitude), 10 m and 5 m/s (position);
        nominal prior on x, y, z only (gravity); no guards. The same on any `vehicle` (F̂ and
        every gain are in units of the error dynamics; the law divides by k_D G).
        """
        return cls(
            beta=np.array(0.1),
            k_p=np.array(0.1),
            k_d=np.array(0.1),
            k_i=np.array(3.0),
            k1=np.array(2.0),
            boundary_layer=np.array(0.0),
            alpha=np.array(2.0),
            delta=np.array(2.0),
            k2_initial=np.array(0.0),
            nominal_prior=np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0]),
            x1_scale=np.array([10.0, 10.0, 10.0, np.pi, np.pi, np.pi]),
            x2_scale=np.array([5.0, 5.0, 5.0, 10.0, 10.0, 10.0]),
        )

    @classmethod
    def tuned(cls, vehicle: NominalVehicle | None = None) -> Gains:
        """Ours, for this plant at 250 Hz: SOSMC's tuned preset plus the adaptation, so that
        SOSMC tuned is exactly this law with α = δ = 0; the nominal F is the prior on every axis;
        α, δ, the guards and the leakage as chosen in ``docs/tuning.md``, AFCN-CSOSMC; u_max
        SOSMC's for `vehicle`."""
        surface = sosmc.Gains.tuned(vehicle)
        return cls(
            beta=surface.beta,
            k_p=surface.k_p,
            k_d=surface.k_d,
            k_i=surface.k_i,
            k1=surface.k1,
            boundary_layer=surface.boundary_layer,
            alpha=np.array([0.1, 0.1, 1.0, 1.0, 1.0, 1.0]),
            delta=np.array(0.5),
            k2_initial=surface.k2,
            nominal_prior=np.array(1.0),
            x1_scale=np.array([10.0, 10.0, 10.0, np.pi, np.pi, np.pi]),
            x2_scale=np.array([5.0, 5.0, 5.0, 10.0, 10.0, 10.0]),
            leakage=0.01,
            pi_max=np.array(100.0),
            k2_max=1.25 * surface.k2,
            u_max=surface.u_max,
        )

    @property
    def regressor_size(self) -> int:
        """Length of ξ: 25 fuzzy rules (for 5 sets) + 2 (L + 1) Chebyshev terms."""
        return self.membership.size**2 + 2 * (self.chebyshev_order + 1)

    @cached_property
    def _kernel_network(self) -> tuple[MembershipArgs, int, int, int]:
        """(the fuzzy sets' ``kernel_args``, their number, L, N) for ``_step_kernel``, once."""
        return self.membership.kernel_args, self.membership.size, int(self.chebyshev_order), self.regressor_size

    @cached_property
    def kernel_gains(self) -> np.ndarray:
        """The kernel's gain stack (``kernel_arrays.gain_stack`` in ``_GAINS``'s layout), the guards that are off as
        +inf, the limit as ±u_max."""
        off = np.inf
        return gain_stack(
            _GAINS,
            beta=self.beta,
            k_p=self.k_p,
            k_d=self.k_d,
            k_i=self.k_i,
            k1=self.k1,
            boundary_layer=self.boundary_layer,
            alpha=self.alpha,
            delta=self.delta,
            nominal_prior=self.nominal_prior,
            x1_scale=self.x1_scale,
            x2_scale=self.x2_scale,
            leakage=self.leakage,
            pi_max=off if self.pi_max is None else self.pi_max,
            k2_max=off if self.k2_max is None else self.k2_max,
            u_lower=-self.u_max,
            u_upper=self.u_max,
        )


@dataclass(frozen=True, eq=False, repr=False)
class State:
    """SOSMC's integral_e and s (…, n), the network weights pi_hat (…, n, N) and k2_hat (…, n)."""

    integral_e: np.ndarray
    s: np.ndarray
    pi_hat: np.ndarray
    k2_hat: np.ndarray

    __repr__ = _readable_repr


def regressor(gains: Gains, inputs: SubsystemInputs) -> np.ndarray:
    """ξ(x) (…, n, N): the fuzzy product basis of (x1, x2) then T_0..T_L(x1), T_0..T_L(x2) (III.55)."""
    fuzzy = product_basis(gains.membership, inputs.x1, gains.membership, inputs.x2)
    t1 = chebyshev_terms(inputs.x1, gains.chebyshev_order, gains.x1_scale)
    t2 = chebyshev_terms(inputs.x2, gains.chebyshev_order, gains.x2_scale)
    return np.concatenate([fuzzy, t1, t2], axis=-1)


def estimate_f(gains: Gains, pi_hat: np.ndarray, xi: np.ndarray, inputs: SubsystemInputs) -> np.ndarray:
    """F̂ = nominal_prior · F_nominal + π̂ᵀ ξ (III.54)."""
    f_hat: np.ndarray = gains.nominal_prior * inputs.f_nominal + np.sum(pi_hat * xi, axis=-1)
    return f_hat


def initial_state(gains: Gains, inputs: SubsystemInputs, previous_u: np.ndarray) -> State:
    """Start on the sliding surface as SOSMC does (``sosmc.initial_state``), with π̂ = 0 (F̂ =
    the prior) and k̂2 = k2_initial."""
    g = gains
    surface = sosmc.initial_state(g, inputs, previous_u)
    pi_hat = np.zeros((*inputs.shape, g.regressor_size))
    k2_hat = np.broadcast_to(g.k2_initial, inputs.shape).copy()
    return State(integral_e=surface.integral_e, s=surface.s, pi_hat=pi_hat, k2_hat=k2_hat)


@njit(cache=True, inline="always")
def regressor_at(
    sets: MembershipArgs,
    rules: int,
    order: int,
    x1: float,
    x2: float,
    x1_scale: float,
    x2_scale: float,
    log_1: np.ndarray,
    log_2: np.ndarray,
    xi: np.ndarray,
) -> None:
    """ξ(x) into xi: the fuzzy product basis of (x1, x2), then T_0..T_L(x1), T_0..T_L(x2)
    (III.55–III.58); `sets` as ``MembershipFunctions.kernel_args``."""
    log_membership_row(*sets, x1, log_1)
    log_membership_row(*sets, x2, log_2)
    product_basis_row(log_1, log_2, xi[:rules])
    chebyshev_row(x1, x1_scale, xi[rules : rules + order + 1])
    chebyshev_row(x2, x2_scale, xi[rules + order + 1 :])


@njit(cache=True, inline="always")
def adapted_weights(
    pi_hat: np.ndarray,
    xi: np.ndarray,
    rate: float,
    k_d: float,
    s_dot: float,
    leakage: float,
    learning: bool,
    dt: float,
    new: np.ndarray,
) -> float:
    """π̂ + dt π̂̇, π̂̇ = −α (k_D ṡ ξ + σ_π π̂) (III.61, sign corrected, σ-modification; 0 while U
    is clipped) into `new`; returns ‖new‖²."""
    norm2 = 0.0
    for m in range(xi.shape[0]):
        pi_dot = -rate * ((k_d * s_dot) * xi[m] + leakage * pi_hat[m]) if learning else 0.0
        new[m] = pi_hat[m] + pi_dot * dt
        norm2 += new[m] * new[m]
    return norm2


@njit(cache=True, inline="always")
def bounded_weights(weights: np.ndarray, norm2: float, bound: float) -> float:
    """‖π̂‖ ≤ bound by radial projection, in place; returns ‖π̂‖."""
    norm: float = np.sqrt(norm2)
    if norm > bound:
        factor = bound / norm
        norm2 = 0.0
        for m in range(weights.shape[0]):
            weights[m] *= factor
            norm2 += weights[m] * weights[m]
        norm = np.sqrt(norm2)
    return norm


@njit(cache=True)
def _step_kernel(
    gains: np.ndarray,
    sets: MembershipArgs,
    set_count: int,
    order: int,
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
    pi_hat: np.ndarray,
    k2_hat: np.ndarray,
    dt: float,
    out: np.ndarray,
    new_pi: np.ndarray,
) -> None:
    """Writes out (6, size): ∫e, s, U, ṡ, k̂2, ‖π̂‖; and new_pi (size, N): π̂."""
    regressors = pi_hat.shape[1]
    rules = regressors - 2 * (order + 1)
    log_1 = np.empty(set_count)
    log_2 = np.empty_like(log_1)
    xi = np.empty(regressors)
    for k in range(x1.shape[0]):
        p = gains[k % gains.shape[0]]
        e = yd[k] - x1[k]
        e_dot = yd_dot[k] - x2[k]
        s_dot = sliding_rate(
            p[_GAINS.beta], p[_GAINS.k_p], p[_GAINS.k_d], p[_GAINS.k_i], e, e_dot, integral_e[k], s[k]
        )  # III.44
        regressor_at(sets, rules, order, x1[k], x2[k], p[_GAINS.x1_scale], p[_GAINS.x2_scale], log_1, log_2, xi)
        f_hat = p[_GAINS.nominal_prior] * f[k] + network_output(pi_hat[k], xi)  # F̂ = prior·F_nominal + π̂ᵀξ (III.54)
        switching = k2_hat[k] * smooth_sign(s_dot, p[_GAINS.boundary_layer])
        u_wanted = sliding_control(
            p[_GAINS.beta],
            p[_GAINS.k_p],
            p[_GAINS.k_d],
            p[_GAINS.k_i],
            p[_GAINS.k1],
            f_hat,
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
        clipped = u != u_wanted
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
            clipped,
            dt,
        )
        out[2, k] = u
        out[3, k] = s_dot
        # While U is clipped, ṡ measures the missing authority, not a model error: learning from
        # it would wind π̂ and k̂2 up, so the adaptation holds (the same rule as ∫e and s).
        norm2 = adapted_weights(
            pi_hat[k], xi, p[_GAINS.alpha], p[_GAINS.k_d], s_dot, p[_GAINS.leakage], not clipped, dt, new_pi[k]
        )
        out[5, k] = bounded_weights(new_pi[k], norm2, p[_GAINS.pi_max])
        k2_dot = 0.0 if clipped else p[_GAINS.delta] * abs(s_dot)  # III.62
        out[4, k] = min(k2_hat[k] + k2_dot * dt, p[_GAINS.k2_max])


def step(
    gains: Gains, state: State, inputs: SubsystemInputs, dt: float
) -> tuple[State, np.ndarray, sosmc.SlidingDiagnostics]:
    """One sample of III.60 with F̂ (III.54) and k̂2, then the adaptation III.61–III.62, with
    SOSMC's anti-windup: one kernel call."""
    shape = inputs.shape
    sets, set_count, order, regressors = gains._kernel_network
    integral_e, s, k2_hat = flats(shape, state.integral_e, state.s, state.k2_hat)
    pi_shape = (*shape, regressors)
    pi_hat = state.pi_hat
    if pi_hat.shape != pi_shape:
        pi_hat = np.array(np.broadcast_to(pi_hat, pi_shape))
    out, out_flat = output(6, shape)
    new_pi = np.empty(pi_shape)
    _step_kernel(
        gains_for(gains.kernel_gains, shape),
        sets,
        set_count,
        order,
        *input_flats(inputs),
        *input_bounds(inputs),
        integral_e,
        s,
        flat_rows(pi_hat),
        k2_hat,
        float(dt),
        out_flat,
        flat_rows(new_pi),
    )
    integral_e, s, u, s_dot, k2_hat, norm = out
    new_state = trusted_record(State, integral_e=integral_e, s=s, pi_hat=new_pi, k2_hat=k2_hat)
    return new_state, u, trusted_record(sosmc.SlidingDiagnostics, adaptive_norm=norm, s_dot=s_dot, k2=state.k2_hat)
