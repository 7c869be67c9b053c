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
equilibria k1 s = k_D(F̂ − F)); a small σ_π makes it decay. The thesis's pure integrators grow without bound under measurement noise
(k̂̇2 ≥ 0 always); the tests show it. Discretisation: forward Euler, as in ``sosmc``.

Anti-windup: SOSMC's (``sosmc.limited_advance``, the same ``u_max``), and while U is clipped
π̂ and k̂2 hold too. ṡ then measures the torque the rotors cannot give, not a model error:
learning from it drove k̂2 to its bound and π̂ to wrong values in the saturated 1 rad steps of
iii-step (the tuned preset diverged after 3.5 s, rotors clipped 98 % of the time).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numba import njit

from fcservice.control import sosmc
from fcservice.control.chebyshev import chebyshev_row, chebyshev_terms
from fcservice.control.fuzzy import MembershipFunctions, log_membership_row, product_basis, product_basis_row
from fcservice.control.kernel_arrays import flats, gain_rows, input_flats, output, stacked_gains
from fcservice.control.laws import AxisGains, GainError, gain_array
from fcservice.control.subsystems import SubsystemInputs
from fcservice.control.types import _readable_repr, trusted_record

__all__ = ["Gains", "State", "initial_state", "step", "regressor", "estimate_f", "torque_limit"]

#: SOSMC's: the same u_max, the same meaning.
torque_limit = sosmc.torque_limit


def _optional_bound(name: str, value: object) -> np.ndarray | None:
    return None if value is None else gain_array(name, value)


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
    def thesis(cls) -> Gains:
        """III.3.3 verbatim for φ, θ, ψ: β = 0.1, k_P = 0.1, k_D = 0.1, k_I = 3, k1 = 2, δ = 2,
        α = 2, sgn; 5 Gaussian sets per input, centres linspace(−3, 3, 5), std 0.034.

        Not in the thesis, ours: the same values for x, y, z (the law divides by k_D G); k̂2(0) = 0;
        L = 3; Chebyshev scales π rad and 10 rad/s (attitude), 10 m and 5 m/s (position);
        nominal prior on x, y, z only (gravity); no guards.
        """
        return cls(
            beta=0.1,
            k_p=0.1,
            k_d=0.1,
            k_i=3.0,
            k1=2.0,
            boundary_layer=0.0,
            alpha=2.0,
            delta=2.0,
            k2_initial=0.0,
            nominal_prior=[1.0, 1.0, 1.0, 0.0, 0.0, 0.0],
            x1_scale=[10.0, 10.0, 10.0, np.pi, np.pi, np.pi],
            x2_scale=[5.0, 5.0, 5.0, 10.0, 10.0, 10.0],
        )

    @classmethod
    def tuned(cls) -> Gains:
        """Ours, for this plant at 250 Hz: SOSMC's tuned preset plus the adaptation, so that
        SOSMC tuned is exactly this law with α = δ = 0 (boundary layer and u_max included). The
        nominal F is the prior on every axis (the network learns only the residual: inertia and mass errors, disturbances);
        k̂2 starts at SOSMC's k2 and may adapt up to 1.25 k2 (δ = 0.5; more raises the rate
        gain k̂2/φ towards what the motor lag allows). α = 1 on φ, θ, ψ: on the plant
        (iii-sine-dist, torque output) α = 5 and 20 diverge once 3 sin(6t) starts, because the
        learning acts as fast state-dependent feedback beside the 20 ms motor lag (on the
        lag-free double integrator α = 20 would cut the iii-step RMSE by 60 % instead of 32 %).
        α = 0.1 on x, y, z: a 1 m reference step drives a large ṡ through the
        reaching phase, and the network then learns the step itself (α = 0.5: 14 cm overshoot
        in the cascade test; α = 2: a 4 rad/s x-y/tilt mode of the sampled cascade at hover is
        unstable, spectral radius 1.0003); α = 1 on z, where the residual is mostly a constant
        (a mass error) that T_0 and the fuzzy basis learn. ‖π̂‖ ≤ 100 only stops drift (the 1 rad step peaks
        near 7); the leakage σ_π = 0.01 (forgetting at α σ_π = 0.01 /s on the attitude) removes
        the neutral mode. Chosen on the chapter III cases of
        ``tests/fcservice/control/test_afcn_csosmc.py`` and the cascade's step-and-circle test.
        """
        surface = sosmc.Gains.tuned()
        return cls(
            beta=surface.beta,
            k_p=surface.k_p,
            k_d=surface.k_d,
            k_i=surface.k_i,
            k1=surface.k1,
            boundary_layer=surface.boundary_layer,
            alpha=[0.1, 0.1, 1.0, 1.0, 1.0, 1.0],
            delta=0.5,
            k2_initial=surface.k2,
            nominal_prior=1.0,
            x1_scale=[10.0, 10.0, 10.0, np.pi, np.pi, np.pi],
            x2_scale=[5.0, 5.0, 5.0, 10.0, 10.0, 10.0],
            leakage=0.01,
            pi_max=100.0,
            k2_max=1.25 * surface.k2,
            u_max=surface.u_max,
        )

    @property
    def regressor_size(self) -> int:
        """Length of ξ: 25 fuzzy rules (for 5 sets) + 2 (L + 1) Chebyshev terms."""
        return self.membership.size**2 + 2 * (self.chebyshev_order + 1)

    @cached_property
    def _kernel_network(self) -> tuple[tuple[object, ...], int, int, int]:
        """(the fuzzy sets' ``kernel_args``, their number, L, N) for ``_step_kernel``, once."""
        return self.membership.kernel_args, self.membership.size, int(self.chebyshev_order), self.regressor_size

    @cached_property
    def _kernel_gains(self) -> tuple[np.ndarray, tuple[int, ...]]:
        """The per-subsystem gains of ``_step_kernel`` stacked (``kernel_arrays.stacked_gains``), the
        guards that are off as +inf (built once per gains: the fields are frozen)."""
        off = np.inf
        return stacked_gains(
            self.beta, self.k_p, self.k_d, self.k_i, self.k1, self.boundary_layer, self.alpha, self.delta,
            self.nominal_prior, self.x1_scale, self.x2_scale, self.leakage,
            off if self.pi_max is None else self.pi_max, off if self.k2_max is None else self.k2_max,
            -self.u_max, self.u_max,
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
    return gains.nominal_prior * inputs.f_nominal + np.sum(pi_hat * xi, axis=-1)


def initial_state(gains: Gains, inputs: SubsystemInputs, previous_u: np.ndarray) -> State:
    """Start on the sliding surface as SOSMC does (``sosmc.initial_state``), with π̂ = 0 (F̂ =
    the prior) and k̂2 = k2_initial."""
    g = gains
    surface = sosmc.on_surface(g.beta, g.k_p, g.k_d, g.k_i, inputs)
    pi_hat = np.zeros((*inputs.shape, g.regressor_size))
    k2_hat = np.broadcast_to(g.k2_initial, inputs.shape).copy()
    return State(integral_e=surface.integral_e, s=surface.s, pi_hat=pi_hat, k2_hat=k2_hat)


@njit(cache=True)
def _step_kernel(gains: np.ndarray, sets: tuple, set_count: int, order: int, x1: np.ndarray, x2: np.ndarray,
                 yd: np.ndarray, yd_dot: np.ndarray, yd_ddot: np.ndarray, f: np.ndarray, g: np.ndarray,
                 u_lower: np.ndarray, u_upper: np.ndarray, integral_e: np.ndarray, s: np.ndarray, pi_hat: np.ndarray,
                 k2_hat: np.ndarray, n: int, dt: float, out: np.ndarray, new_pi: np.ndarray) -> None:
    """``step`` on flat (runs·n) arrays, π̂ (runs·n, N); gains (16, n or runs·n) as
    ``Gains._kernel_gains``, bounds (n or runs·n), the fuzzy sets (`set_count` of them) as
    ``MembershipFunctions.kernel_args``. Writes out (6, runs·n): ∫e, s, U, ṡ, k̂2, ‖π̂‖; and new_pi
    (runs·n, N): π̂."""
    size, regressors = pi_hat.shape
    rules = regressors - 2 * (order + 1)
    log_1 = np.empty(set_count)
    log_2 = np.empty_like(log_1)
    xi = np.empty(regressors)
    per_run_gains = gains.shape[1] > n
    per_run_bounds = u_lower.shape[0] > n
    for k in range(size):
        j = k if per_run_gains else k % n
        b = k if per_run_bounds else k % n
        beta, k_p, k_d, k_i, k1, layer = gains[0, j], gains[1, j], gains[2, j], gains[3, j], gains[4, j], gains[5, j]
        alpha, delta, prior, leakage = gains[6, j], gains[7, j], gains[8, j], gains[11, j]
        pi_max, k2_max = gains[12, j], gains[13, j]
        e = yd[k] - x1[k]
        e_dot = yd_dot[k] - x2[k]
        s_dot = sosmc._sliding_rate(beta, k_p, k_d, k_i, e, e_dot, integral_e[k], s[k])
        # ξ(x): the fuzzy product basis of (x1, x2), then T_0..T_L(x1), T_0..T_L(x2) (III.55–III.58)
        log_membership_row(*sets, x1[k], log_1)
        log_membership_row(*sets, x2[k], log_2)
        product_basis_row(log_1, log_2, xi[:rules])
        chebyshev_row(x1[k], gains[9, j], xi[rules:rules + order + 1])
        chebyshev_row(x2[k], gains[10, j], xi[rules + order + 1:])
        f_hat = 0.0
        for m in range(regressors):
            f_hat += pi_hat[k, m] * xi[m]
        f_hat = prior * f[k] + f_hat  # F̂ = prior·F_nominal + π̂ᵀξ (III.54)
        switching = k2_hat[k] * sosmc._smooth_sign(s_dot, layer)
        u_wanted = sosmc._sliding_control(beta, k_p, k_d, k_i, k1, f_hat, switching, s[k], s_dot, yd_ddot[k], e, e_dot,
                                          g[k])
        u = sosmc._clip(u_wanted, u_lower[b], u_upper[b])
        clipped = u != u_wanted  # SOSMC's anti-windup (``sosmc.limited_advance``)
        out[0, k] = sosmc._advanced_integral(beta, k_p, k_d, k_i, integral_e[k], s[k], e, e_dot, clipped, dt)
        out[1, k] = sosmc._advanced_s(s[k], s_dot, clipped, dt)
        out[2, k] = u
        out[3, k] = s_dot
        # While U is clipped, ṡ measures the missing authority, not a model error: learning from
        # it would wind π̂ and k̂2 up, so the adaptation holds (the same rule as ∫e and s).
        norm2 = 0.0
        for m in range(regressors):
            pi_dot = 0.0 if clipped else -alpha * ((k_d * s_dot) * xi[m] + leakage * pi_hat[k, m])  # III.61, σ-mod
            weight = pi_hat[k, m] + pi_dot * dt
            new_pi[k, m] = weight
            norm2 += weight * weight
        norm = np.sqrt(norm2)
        if norm > pi_max:  # ‖π̂‖ ≤ pi_max by radial projection
            factor = pi_max / norm
            norm2 = 0.0
            for m in range(regressors):
                new_pi[k, m] *= factor
                norm2 += new_pi[k, m] * new_pi[k, m]
            norm = np.sqrt(norm2)
        out[5, k] = norm
        k2_dot = 0.0 if clipped else delta * abs(s_dot)  # III.62
        out[4, k] = min(k2_hat[k] + k2_dot * dt, k2_max)


def step(
    gains: Gains, state: State, inputs: SubsystemInputs, dt: float
) -> tuple[State, np.ndarray, sosmc.SlidingDiagnostics]:
    """One sample of III.60 with F̂ (III.54) and k̂2, then the adaptation III.61–III.62, with
    SOSMC's anti-windup (``sosmc.limited_advance``): one kernel call."""
    g = gains
    shape = inputs.shape
    size = inputs.x1.size
    stacked = gain_rows(g._kernel_gains, shape)
    if inputs.u_lower is None:
        u_lower, u_upper = stacked[14], stacked[15]
    else:
        u_lower, u_upper = flats(shape, inputs.u_lower, inputs.u_upper)
    integral_e, s, k2_hat = flats(shape, state.integral_e, state.s, state.k2_hat)
    sets, set_count, order, regressors = g._kernel_network
    pi_shape = (*shape, regressors)
    pi_hat = state.pi_hat
    if pi_hat.size != size * regressors:
        pi_hat = np.array(np.broadcast_to(pi_hat, pi_shape))
    out, out_flat = output(6, shape)
    new_pi = np.empty(pi_shape)
    _step_kernel(
        stacked, sets, set_count, order, *input_flats(inputs),
        u_lower, u_upper, integral_e, s, pi_hat if pi_hat.ndim == 2 else pi_hat.reshape(size, regressors), k2_hat,
        shape[-1], float(dt), out_flat, new_pi if len(shape) == 1 else new_pi.reshape(size, regressors),
    )
    integral_e, s, u, s_dot, k2_hat, norm = out
    new_state = trusted_record(State, integral_e=integral_e, s=s, pi_hat=new_pi, k2_hat=k2_hat)
    return new_state, u, trusted_record(sosmc.SlidingDiagnostics, adaptive_norm=norm, s_dot=s_dot, k2=state.k2_hat)
