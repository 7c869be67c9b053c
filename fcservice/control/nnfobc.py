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

A step is one numba kernel: per run and subsystem, FOBC's fractional terms
(``fobc.fractional_terms_at``), then one small helper per equation (network estimate,
IV.24, IV.25, IV.26–IV.27 with the projection and the norm bound, IV.28–IV.29), in scalar
code, so no temporaries of batch size (``nnfobc_kernels``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property
from typing import Any, Self

import numpy as np

from fcservice.control import fobc
from fcservice.control.kernel_arrays import flat, flat_rows, gain_stack, gains_for, input_flats, output
from fcservice.control.laws import GainError, gain_array, select_axes
from fcservice.control.nnfobc_kernels import GAINS, basis_kernel, step_kernel
from fcservice.control.rbf import RbfLayer
from fcservice.control.subsystems import (
    SubsystemIndex,
    SubsystemInputs,
    authority_ratio,
    axis_indices,
    hover_input_gains,
)
from fcservice.control.types import LawDiagnostics, _readable_repr, trusted_record
from fcservice.control.vehicle import NominalVehicle

__all__ = ["NETWORK", "Gains", "NetworkDiagnostics", "State", "basis", "initial_state", "step"]

#: IV.6: the (2, 5, 1) network, centres (c, c) for c in linspace(−3, 3, 5), width b = 1.
NETWORK = RbfLayer.on_diagonal(inputs=2, nodes=5, span=3.0, width=1.0)
#: Network inputs are clamped to the centres' span: the compact set Ω_χ of IV.16.
_SPAN = float(np.max(np.abs(NETWORK.centres)))
_CENTRES, _WIDTH = NETWORK.centres, float(NETWORK.width)


@dataclass(frozen=True, eq=False, repr=False)
class Gains:
    """Per-subsystem gains, arrays (n,) in AXES order (scalars broadcast to all six).

    c, c_check, eta1, eta2, q, r, x_term, epsilon: the FOBC part (see ``fobc.Gains``).
    rho (ϱ), alpha (α > 0 in Ĝ/(Ĝ² + α)), gamma_f, gamma_g (learning rates), sigma_f, sigma_g
    (leakage), rho_f, rho_g (robust-gain rates). g0_factor, g_min_factor: prior on G.
    sign_width φ [same unit as e2] of tanh(e2/φ). weight_bound on ‖π̂_F‖ [units of F],
    g_weight_bound on ‖π̂_G‖ [units of G] (None: weight_bound), robust_bound on ε̂.
    input_scale (n, 2): χ is divided by it before the network. normalised_basis: H/ΣH.

    The presets (`from_fractional`) derive from the vehicle what is bound to its input gain G
    (``subsystems.authority_ratio``): α ∝ G², γ_G and ρ_G ∝ G² (Ĝ learns at the same relative
    rate), g_weight_bound ∝ G; what is in units of F (accelerations) is the same on any vehicle.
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
    g_weight_bound: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.g_weight_bound is None:
            object.__setattr__(self, "g_weight_bound", self.weight_bound)
        object.__setattr__(self, "g_weight_bound", gain_array("g_weight_bound", self.g_weight_bound, finite=False))
        for name in ("alpha", "g0_factor", "g_min_factor"):
            object.__setattr__(self, name, gain_array(name, getattr(self, name)))
        for name in ("rho", "gamma_f", "gamma_g", "sigma_f", "sigma_g", "rho_f", "rho_g", "sign_width"):
            object.__setattr__(self, name, gain_array(name, getattr(self, name), positive=False))
        object.__setattr__(self, "weight_bound", gain_array("weight_bound", self.weight_bound, finite=False))
        object.__setattr__(
            self, "robust_bound", gain_array("robust_bound", self.robust_bound, positive=False, finite=False)
        )
        scale = np.array(self.input_scale, dtype=float)
        if scale.ndim < 2:
            scale = np.broadcast_to(scale, (len(self.alpha), 2)).copy()
        if scale.shape[-1] != 2 or not np.all(np.isfinite(scale)) or np.any(scale <= 0.0):
            raise GainError(f"input_scale must be finite, > 0 and shaped (n, 2), got {scale}")
        scale.setflags(write=False)
        object.__setattr__(self, "input_scale", scale)

    @classmethod
    def from_fractional(cls, fractional: fobc.Gains, vehicle: NominalVehicle | None = None, **overrides: Any) -> Self:
        """The backstepping part ``fractional`` with our adaptation constants for `vehicle` (the
        thesis one when None; ``overrides`` replace any of them; how they were chosen:
        ``docs/tuning.md``, NNFOBC). The numbers below are the thesis vehicle's; those bound to
        G move with the vehicle's authority r = G/G_thesis (``subsystems.authority_ratio``)."""
        vehicle = vehicle if vehicle is not None else NominalVehicle()
        ratio = authority_ratio(vehicle)
        weight_bound = np.array([50.0, 50.0, 50.0, 500.0, 500.0, 500.0])
        # numbers and lists as well as arrays: `__post_init__` makes each field its array
        base: dict[str, Any] = dict(
            fractional=fractional,
            rho=[1.0, 1.0, 1.0, 2.0, 2.0, 2.0],
            alpha=0.01 * hover_input_gains(vehicle) ** 2,  # Ĝ/(Ĝ² + α) ≈ 0.99/Ĝ at the nominal G
            gamma_f=[10.0, 10.0, 20.0, 100.0, 100.0, 50.0],
            gamma_g=np.array([0.05, 0.05, 0.5, 20.0, 20.0, 50.0]) * ratio**2,
            sigma_f=0.01,
            sigma_g=0.01,
            rho_f=0.05,
            rho_g=0.0,
            g0_factor=1.0,
            g_min_factor=0.3,
            sign_width=[0.05, 0.05, 0.05, 0.05, 0.05, 0.05],
            weight_bound=weight_bound,
            g_weight_bound=weight_bound * ratio,
            robust_bound=[2.0, 2.0, 2.0, 10.0, 10.0, 5.0],
            input_scale=[[5.0, 3.0], [5.0, 3.0], [5.0, 3.0], [0.5, 3.0], [0.5, 3.0], [1.0, 3.0]],
            normalised_basis=True,
        )
        base.update(overrides)
        return cls(**base)

    @classmethod
    def thesis(cls, vehicle: NominalVehicle | None = None) -> Gains:
        """Table IV.1 for NNFOBC verbatim (C = 1.5, Č = 4, η1 = 4.5, η2 = 3.5 on every
        subsystem, q = 0.3, r = 0.1, the (2, 5, 1) network with b = 1 on raw inputs). The thesis
        gives none of ϱ, α, γ, σ, ρ, ε: ours, as in `tuned`."""
        fractional = fobc.Gains(c=np.array(1.5), c_check=np.array(4.0), eta1=np.array(4.5), eta2=np.array(3.5))
        return cls.from_fractional(fractional, vehicle, input_scale=1.0, normalised_basis=False)

    @classmethod
    def tuned(cls, vehicle: NominalVehicle | None = None) -> Gains:
        """Ours: FOBC's tuned backstepping gains, the normalised basis and the adaptation
        constants of `from_fractional` for `vehicle` (``docs/tuning.md``, NNFOBC)."""
        return cls.from_fractional(fobc.Gains.tuned(), vehicle)

    # Constants of every step, derived once per gains (the fields are frozen).
    @cached_property
    def g_floor_factor(self) -> np.ndarray:
        """G_min / |G_nominal| = g_min_factor · g0_factor."""
        factor: np.ndarray = self.g_min_factor * self.g0_factor
        return factor

    @cached_property
    def kernel_gains(self) -> np.ndarray:
        """The per-subsystem constants of the kernels, stacked in ``nnfobc_kernels.GAINS``'s layout
        (``kernel_arrays.gain_stack``)."""
        fractional = self.fractional
        assert self.g_weight_bound is not None  # `__post_init__` set it (weight_bound when not given)
        return gain_stack(
            GAINS,
            c=fractional.c,
            c_check=fractional.c_check,
            eta1=fractional.eta1,
            eta2=fractional.eta2,
            epsilon=fractional.epsilon,
            alpha=self.alpha,
            rho=self.rho,
            sign_width=self.sign_width,
            gamma_f=self.gamma_f,
            gamma_g=self.gamma_g,
            sigma_f=self.sigma_f,
            sigma_g=self.sigma_g,
            rho_f=self.rho_f,
            rho_g=self.rho_g,
            g_floor_factor=self.g_floor_factor,
            weight_bound=self.weight_bound,
            g_weight_bound=self.g_weight_bound,
            robust_bound=self.robust_bound,
            scale_x1=self.input_scale[..., 0],
            scale_x2=self.input_scale[..., 1],
        )

    def select(self, index: SubsystemIndex) -> Gains:
        """The gains of a subset of AXES (names, slice or positions)."""
        selected: Gains = select_axes(self, index)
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
    shape = inputs.shape
    h = np.empty(shape + (NETWORK.nodes,))
    x1, x2 = input_flats(inputs)[:2]
    basis_kernel(
        x1,
        x2,
        gains_for(gains.kernel_gains, shape),
        gains.normalised_basis,
        _CENTRES,
        _WIDTH,
        _SPAN,
        h.reshape(-1, NETWORK.nodes),
    )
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


def step(
    gains: Gains, state: State, inputs: SubsystemInputs, dt: float
) -> tuple[State, np.ndarray, NetworkDiagnostics]:
    """One sample of IV.23–IV.29 (with FOBC's Q, Q̇, X)."""
    shape = inputs.shape
    nodes = NETWORK.nodes
    weight_shape = shape + (nodes,)
    if not (
        state.eps_f.shape == state.eps_g.shape == shape
        and state.pi_f.shape == state.pi_g.shape == state.pi_f0.shape == state.pi_g0.shape == weight_shape
    ):
        state = _broadcast_state(state, shape, weight_shape)
    fo_state, operators = fobc.operator_arguments(gains.fractional, state.fractional, inputs, dt)
    out, out_flat = output(_OUTPUTS, shape)
    weights = np.empty((2,) + weight_shape)
    step_kernel(
        *(input_flats(inputs) + (gains.fractional.fractional_active,) + operators),
        flat(state.eps_f, shape),
        flat(state.eps_g, shape),
        flat_rows(state.pi_f),
        flat_rows(state.pi_g),
        flat_rows(state.pi_f0),
        flat_rows(state.pi_g0),
        gains_for(gains.kernel_gains, shape),
        gains.normalised_basis,
        _CENTRES,
        _WIDTH,
        _SPAN,
        float(dt),
        out_flat,
        weights.reshape(2, -1, nodes),
    )
    u, f_hat, g_hat, eps_f, eps_g, norm = out
    new_state = trusted_record(
        State,
        fractional=fo_state,
        pi_f=weights[0],
        pi_g=weights[1],
        pi_f0=state.pi_f0,
        pi_g0=state.pi_g0,
        eps_f=eps_f,
        eps_g=eps_g,
    )
    return new_state, u, trusted_record(NetworkDiagnostics, adaptive_norm=norm, f_hat=f_hat, g_hat=g_hat)


# Rows of the step kernel's output: u, F̂, Ĝ, ε̂_F, ε̂_G, the adaptive norm.
_OUTPUTS = 6


def _broadcast_state(state: State, shape: tuple[int, ...], weight_shape: tuple[int, ...]) -> State:
    """The state's arrays broadcast to the runs of `shape`, as numpy's broadcasting allowed a
    state from runs shaped otherwise (a single run's state for many runs, say)."""

    def spread(x: np.ndarray, to: tuple[int, ...]) -> np.ndarray:
        return np.array(np.broadcast_to(x, to), dtype=float)

    return State(
        state.fractional,
        spread(state.pi_f, weight_shape),
        spread(state.pi_g, weight_shape),
        spread(state.pi_f0, weight_shape),
        spread(state.pi_g0, weight_shape),
        spread(state.eps_f, shape),
        spread(state.eps_g, shape),
    )
