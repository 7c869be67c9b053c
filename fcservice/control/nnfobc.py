"""NNFOBC — RBF-network fractional-order backstepping (IV.5–IV.8, IV.14–IV.29, ``controllers.md``).

F_i and G_i are unknown and learned online by radial basis function networks on
χ_i = [x_{i,1}, x_{i,2}]:

    F̂ = π̂_Fᵀ H(χ),  Ĝ = π̂_Gᵀ H(χ)                                       (IV.14–IV.15, IV.18–IV.19)
    U      = u_NN + u_rob                                                 (IV.23)
    u_NN   = Ĝ/(Ĝ² + α) (−F̂ + e1 − Č e2 + X + Q̇)                          (IV.24)
    u_rob  = Ĝ/(Ĝ² + α) (−ϱ e2 − (ε̂_F + ε̂_G |u_NN|) sgn(e2))              (IV.25, corrected)
    π̂̇_F = γ_F (e2 H − σ_F (π̂_F − π̂_F,0))                                 (IV.26, corrected)
    π̂̇_G = γ_G (e2 H u_NN − σ_G (π̂_G − π̂_G,0))                            (IV.27, corrected)
    ε̂̇_F = ρ_F |e2|,   ε̂̇_G = ρ_G |e2 u_NN|                                (IV.28–IV.29)

with Q, Q̇, e2 and X of FOBC (``fobc``). NNBC (``nnbc``) is this law with η1 = η2 = 0.

Prior knowledge (documented choices, each a parameter):

- the sign of G and a rough magnitude: G_0 = ``g0_factor``·G_nominal(χ0); π̂_G starts with
  equal weights so that Ĝ(χ0) = G_0, and a projection keeps Ĝ ≥ G_min = ``g_min_factor``·G_0;
- π̂_F starts with equal weights so that F̂(χ0) = −u_prev (Ĝ0² + α)/Ĝ0: the previous command
  (hover thrust at the first start, the old law's last U at a switch) is taken to balance the
  dynamics, which is what makes a start or a switch bumpless;
- the σ-modification leaks towards these initial weights π̂_0 rather than towards 0 (the proof
  of IV.31–IV.43 is unchanged with π̃ = π̄ − π̂ and any fixed π̂_0; with π̂_0 = 0 it is the
  spec's law). Leaking to 0 would unlearn gravity in the z subsystem.

Practical guards: sgn is smoothed to tanh(e2/φ) (``sign_width`` φ; 0 gives sgn); ‖π̂‖ is
projected onto a ball of radius ``weight_bound`` and ε̂ clipped at ``robust_bound`` (pure
integrators grow for ever under noise; ``inf`` switches a bound off); network inputs are
divided by ``input_scale`` and clamped to the centres' span (the compact set Ω_χ of IV.16);
``normalised_basis`` divides H by ΣH_j, so equal weights represent a constant exactly (the
thesis preset keeps the raw Gaussians). Adaptation advances by forward Euler at dt.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from fcservice.control import fobc
from fcservice.control.bc import errors
from fcservice.control.laws import GainError, gain_array, select_axes
from fcservice.control.rbf import RbfLayer, rbf_basis
from fcservice.control.sosmc import smooth_sign
from fcservice.control.subsystems import SubsystemInputs, axis_indices, nominal_model
from fcservice.control.types import LawDiagnostics, _readable_repr
from fcservice.control.vehicle import NominalVehicle

__all__ = ["NETWORK", "Gains", "NetworkDiagnostics", "State", "basis", "initial_state", "step"]

#: IV.6: the (2, 5, 1) network, centres (c, c) for c in linspace(−3, 3, 5), width b = 1.
NETWORK = RbfLayer.on_diagonal(inputs=2, nodes=5, span=3.0, width=1.0)
#: Network inputs are clamped to the centres' span: the compact set Ω_χ of IV.16.
_SPAN = float(np.max(np.abs(NETWORK.centres)))


@dataclass(frozen=True, eq=False, repr=False)
class Gains:
    """Per-subsystem gains, arrays (n,) in AXES order (scalars broadcast to all six).

    c, c_check, eta1, eta2, q, r, x_term, epsilon: the FOBC part (see ``fobc.Gains``).
    rho (ϱ), alpha (α > 0 in Ĝ/(Ĝ² + α)), gamma_f, gamma_g (learning rates), sigma_f, sigma_g
    (leakage), rho_f, rho_g (robust-gain rates). g0_factor, g_min_factor: prior on G.
    sign_width φ [same unit as e2] of tanh(e2/φ). weight_bound on ‖π̂‖, robust_bound on ε̂.
    input_scale (n, 2): χ is divided by it before the network. normalised_basis: H/ΣH.
    """

    fractional: fobc.Gains
    rho: np.ndarray
    alpha: np.ndarray
    gamma_f: np.ndarray
    gamma_g: np.ndarray
    sigma_f: np.ndarray
    sigma_g: np.ndarray
    rho_f: np.ndarray
    rho_g: np.ndarray
    g0_factor: np.ndarray
    g_min_factor: np.ndarray
    sign_width: np.ndarray
    weight_bound: np.ndarray
    robust_bound: np.ndarray
    input_scale: np.ndarray
    normalised_basis: bool = True

    def __post_init__(self) -> None:
        for name in ("alpha", "g0_factor", "g_min_factor"):
            object.__setattr__(self, name, gain_array(name, getattr(self, name)))
        for name in ("rho", "gamma_f", "gamma_g", "sigma_f", "sigma_g", "rho_f", "rho_g", "sign_width"):
            object.__setattr__(self, name, gain_array(name, getattr(self, name), positive=False))
        object.__setattr__(self, "weight_bound", gain_array("weight_bound", self.weight_bound, finite=False))
        object.__setattr__(self, "robust_bound", gain_array("robust_bound", self.robust_bound, positive=False, finite=False))
        scale = np.array(self.input_scale, dtype=float)
        if scale.ndim < 2:
            scale = np.broadcast_to(scale, (len(self.alpha), 2)).copy()
        if scale.shape[-1] != 2 or not np.all(np.isfinite(scale)) or np.any(scale <= 0.0):
            raise GainError(f"input_scale must be finite, > 0 and shaped (n, 2), got {scale}")
        scale.setflags(write=False)
        object.__setattr__(self, "input_scale", scale)

    @classmethod
    def from_fractional(cls, fractional: fobc.Gains, **overrides: object) -> Gains:
        """The backstepping part ``fractional`` with our adaptation constants (``overrides``
        replace any of them)."""
        # α relative to the nominal G² of the thesis vehicle (hover): Ĝ/(Ĝ² + α) ≈ 0.99/Ĝ.
        _, g_nominal = nominal_model(NominalVehicle(), np.zeros(6), np.zeros(6))
        base = dict(
            fractional=fractional,
            rho=[1.0, 1.0, 1.0, 2.0, 2.0, 2.0],
            alpha=0.01 * g_nominal**2,
            gamma_f=[10.0, 10.0, 20.0, 100.0, 100.0, 50.0],
            gamma_g=[0.05, 0.05, 0.5, 20.0, 20.0, 50.0],
            sigma_f=0.01,
            sigma_g=0.01,
            rho_f=0.05,
            rho_g=0.0,
            g0_factor=1.0,
            g_min_factor=0.3,
            sign_width=[0.05, 0.05, 0.05, 0.05, 0.05, 0.05],
            weight_bound=[50.0, 50.0, 50.0, 500.0, 500.0, 500.0],
            robust_bound=[2.0, 2.0, 2.0, 10.0, 10.0, 5.0],
            input_scale=[[5.0, 3.0], [5.0, 3.0], [5.0, 3.0], [0.5, 3.0], [0.5, 3.0], [1.0, 3.0]],
            normalised_basis=True,
        )
        base.update(overrides)
        return cls(**base)  # type: ignore[arg-type]

    @classmethod
    def thesis(cls) -> Gains:
        """Table IV.1 for NNFOBC verbatim (C = 1.5, Č = 4, η1 = 4.5, η2 = 3.5 on every
        subsystem, q = 0.3, r = 0.1, the (2, 5, 1) network with b = 1 on raw inputs). The thesis
        gives none of ϱ, α, γ, σ, ρ, ε: ours, as in `tuned`."""
        fractional = fobc.Gains(c=1.5, c_check=4.0, eta1=4.5, eta2=3.5)
        return cls.from_fractional(fractional, input_scale=1.0, normalised_basis=False)

    @classmethod
    def tuned(cls) -> Gains:
        """Ours: FOBC's tuned backstepping gains and the normalised basis. The learning rates
        were set by trial in closed loop on the plant (hover, 1 m step, circle, +30 % mass,
        +50 % inertia): the loop e2 ↔ F̂ behaves like s² + Č s + γ_F‖H‖², so γ_F (10 x, y;
        20 z; 100 φ, θ; 50 ψ) keeps its damping ζ ≳ 0.3 with ‖H‖² ≤ 1 while F̂ absorbs a 30 %
        mass error within ~1 s; γ_G is small for the translational axes, where U·e2 is large,
        and smaller still on x, y (0.05): there Ĝ learns through the vehicle's attitude loop,
        whose lag (and, on iv-ramp, +50 % inertia) it cannot tell from a smaller input gain — at
        0.5, in attitude output, NNFOBC's iv-ramp grew into an x–y oscillation with 50–80° tilts
        (position RMSE 1.73 m; 0.14 m at 0.05; torque output 0.129 → 0.140 m).
        ϱ, α = 0.01 G_nominal², σ = 0.01, ρ_F = 0.05, ρ_G = 0 (ε̂_G off), φ = 0.05, bounds:
        see `from_fractional`."""
        return cls.from_fractional(fobc.Gains.tuned())

    # Constants of every step, derived once per gains (the fields are frozen).
    @cached_property
    def g_floor_factor(self) -> np.ndarray:
        """G_min / |G_nominal| = g_min_factor · g0_factor."""
        return self.g_min_factor * self.g0_factor

    @cached_property
    def smooth_sign_everywhere(self) -> bool:
        """Whether every φ > 0, so that sgn is tanh(e2/φ) on every subsystem."""
        return bool(np.all(self.sign_width > 0.0))

    def select(self, index: object) -> Gains:
        """The gains of a subset of AXES (names, slice or positions)."""
        selected = select_axes(self, index)
        return replace(
            selected,
            fractional=self.fractional.select(index),
            input_scale=self.input_scale[axis_indices(index)],
        )

    __repr__ = _readable_repr


@dataclass(frozen=True, eq=False, repr=False)
class State:
    """fractional: FOBC's operator states. pi_f, pi_g (..., n, 5): network weights; pi_f0, pi_g0
    their initial values (the leakage target). eps_f, eps_g (..., n): robust gains ε̂."""

    fractional: fobc.State
    pi_f: np.ndarray
    pi_g: np.ndarray
    pi_f0: np.ndarray
    pi_g0: np.ndarray
    eps_f: np.ndarray
    eps_g: np.ndarray

    __repr__ = _readable_repr


@dataclass(frozen=True, eq=False, repr=False)
class NetworkDiagnostics(LawDiagnostics):
    """LawDiagnostics plus f_hat, g_hat (..., n): the networks' estimates used in this step
    (g_hat after the floor G_min)."""

    f_hat: np.ndarray
    g_hat: np.ndarray

    __repr__ = _readable_repr


def basis(gains: Gains, inputs: SubsystemInputs) -> np.ndarray:
    """H(χ) (..., n, 5) on χ = [x1, x2] / input_scale, clamped to the centres' span."""
    # χ written into one array rather than stacked, clamped in place: each numpy call is
    # ~1 µs of overhead on these (3, 2) arrays, more than its arithmetic
    chi = np.empty(inputs.shape + (2,))
    chi[..., 0] = inputs.x1
    chi[..., 1] = inputs.x2
    chi /= gains.input_scale
    np.maximum(chi, -_SPAN, out=chi)
    np.minimum(chi, _SPAN, out=chi)
    h = rbf_basis(NETWORK, chi)
    if gains.normalised_basis:
        h /= h.sum(axis=-1, keepdims=True)
    return h


def initial_state(gains: Gains, inputs: SubsystemInputs, previous_u: np.ndarray) -> State:
    """Equal weights with Ĝ(χ0) = G_0 and F̂(χ0) = −u_prev (G_0² + α)/G_0 (bumpless start)."""
    h = basis(gains, inputs)
    h_sum = np.sum(h, axis=-1)
    g0 = gains.g0_factor * inputs.g_nominal
    previous_u = np.broadcast_to(np.asarray(previous_u, dtype=float), inputs.shape)
    f0 = -previous_u * (g0**2 + gains.alpha) / g0
    nodes = h.shape[-1]
    pi_g = np.repeat((g0 / h_sum)[..., None], nodes, axis=-1)
    pi_f = np.repeat((f0 / h_sum)[..., None], nodes, axis=-1)
    zeros = np.zeros(inputs.shape)
    return State(
        fractional=fobc.initial_state(gains.fractional, inputs, previous_u),
        pi_f=pi_f,
        pi_g=pi_g,
        pi_f0=pi_f.copy(),
        pi_g0=pi_g.copy(),
        eps_f=zeros,
        eps_g=zeros.copy(),
    )


def _bounded(pi: np.ndarray, bound: np.ndarray) -> np.ndarray:
    norm = np.sqrt((pi * pi).sum(axis=-1, keepdims=True))
    return pi * np.minimum(1.0, bound[..., None] / np.maximum(norm, 1e-300))


def step(gains: Gains, state: State, inputs: SubsystemInputs, dt: float) -> tuple[State, np.ndarray, NetworkDiagnostics]:
    """One sample of IV.23–IV.29 (with FOBC's Q, Q̇, X)."""
    fo_state, fo, fo_dot, x_term = fobc.fractional_terms(gains.fractional, state.fractional, inputs, dt)
    e1, e2, q_dot = errors(gains.fractional.c, inputs, fo, fo_dot)
    h = basis(gains, inputs)
    g_min = gains.g_floor_factor * np.abs(inputs.g_nominal)
    f_hat = (state.pi_f * h).sum(axis=-1)
    g_hat = np.maximum((state.pi_g * h).sum(axis=-1), g_min)
    k = g_hat / (g_hat**2 + gains.alpha)
    u_nn = k * (-f_hat + e1 - gains.fractional.c_check * e2 + x_term + q_dot)
    if gains.smooth_sign_everywhere:
        sign = np.tanh(e2 / gains.sign_width)   # smooth_sign's value where every φ > 0
    else:
        sign = smooth_sign(e2, gains.sign_width)
    e2_u_nn = e2 * u_nn
    u_rob = k * (-gains.rho * e2 - (state.eps_f + state.eps_g * np.abs(u_nn)) * sign)
    u = u_nn + u_rob

    pi_f = state.pi_f + dt * gains.gamma_f[..., None] * (
        e2[..., None] * h - gains.sigma_f[..., None] * (state.pi_f - state.pi_f0)
    )
    pi_g = state.pi_g + dt * gains.gamma_g[..., None] * (
        e2_u_nn[..., None] * h - gains.sigma_g[..., None] * (state.pi_g - state.pi_g0)
    )
    # Projection Ĝ ≥ G_min at the current χ: the smallest weight change along H that lifts Ĝ.
    shortfall = np.maximum(g_min - (pi_g * h).sum(axis=-1), 0.0)
    pi_g = pi_g + (shortfall / np.maximum((h * h).sum(axis=-1), 1e-300))[..., None] * h
    # The norm bound has the last word (where H is tiny the projection's step is large);
    # Ĝ is floored at G_min where it is used anyway.
    pi_f = _bounded(pi_f, gains.weight_bound)
    pi_g = _bounded(pi_g, gains.weight_bound)
    eps_f = np.minimum(state.eps_f + dt * gains.rho_f * np.abs(e2), gains.robust_bound)
    eps_g = np.minimum(state.eps_g + dt * gains.rho_g * np.abs(e2_u_nn), gains.robust_bound)

    new_state = State(fo_state, pi_f, pi_g, state.pi_f0, state.pi_g0, eps_f, eps_g)
    norm = np.sqrt((pi_f * pi_f).sum(axis=-1) + (pi_g * pi_g).sum(axis=-1) + eps_f**2 + eps_g**2)
    return new_state, u, NetworkDiagnostics(adaptive_norm=norm, f_hat=f_hat, g_hat=g_hat)
