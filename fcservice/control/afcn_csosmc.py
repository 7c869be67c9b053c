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

import numpy as np

from fcservice.control import sosmc
from fcservice.control.chebyshev import chebyshev_terms
from fcservice.control.fuzzy import MembershipFunctions, product_basis
from fcservice.control.laws import AxisGains, GainError, gain_array
from fcservice.control.subsystems import SubsystemInputs
from fcservice.control.types import _readable_repr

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


def _project(pi_hat: np.ndarray, pi_max: np.ndarray | None) -> np.ndarray:
    if pi_max is None:
        return pi_hat
    norm = np.linalg.norm(pi_hat, axis=-1)
    outside = norm > pi_max
    factor = np.where(outside, pi_max / np.where(outside, norm, 1.0), 1.0)
    return pi_hat * factor[..., None]


def step(
    gains: Gains, state: State, inputs: SubsystemInputs, dt: float
) -> tuple[State, np.ndarray, sosmc.SlidingDiagnostics]:
    """One sample of III.60 with F̂ (III.54) and k̂2, then the adaptation III.61–III.62."""
    g = gains
    surface = sosmc.State(integral_e=state.integral_e, s=state.s)
    s_dot = sosmc.sliding_rate(g.beta, g.k_p, g.k_d, g.k_i, surface, inputs)
    xi = regressor(g, inputs)
    f_hat = estimate_f(g, state.pi_hat, xi, inputs)
    switching = state.k2_hat * sosmc.smooth_sign(s_dot, g.boundary_layer)
    u_wanted = sosmc.sliding_control(g.beta, g.k_p, g.k_d, g.k_i, g.k1, f_hat, switching, state.s, s_dot, inputs)
    new_surface, u, clipped = sosmc.limited_advance(
        g.beta, g.k_p, g.k_d, g.k_i, g.u_max, surface, s_dot, u_wanted, inputs, dt
    )

    # While U is clipped, ṡ measures the missing authority, not a model error: learning from
    # it would wind π̂ and k̂2 up, so the adaptation holds (the same rule as ∫e and s).
    learning = ~clipped
    pi_dot = -g.alpha[..., None] * ((g.k_d * s_dot)[..., None] * xi + g.leakage[..., None] * state.pi_hat)
    pi_hat = _project(state.pi_hat + np.where(learning[..., None], pi_dot, 0.0) * dt, g.pi_max)
    k2_hat = state.k2_hat + np.where(learning, g.delta * np.abs(s_dot), 0.0) * dt
    if g.k2_max is not None:
        k2_hat = np.minimum(k2_hat, g.k2_max)
    new_state = State(integral_e=new_surface.integral_e, s=new_surface.s, pi_hat=pi_hat, k2_hat=k2_hat)
    diagnostics = sosmc.SlidingDiagnostics(
        adaptive_norm=np.linalg.norm(pi_hat, axis=-1), s_dot=s_dot, k2=state.k2_hat
    )
    return new_state, u, diagnostics
