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

A step is one numba kernel: per run and subsystem, FOBC's fractional terms (``fobc.fractional_sample``)
and scalar loops over the RBF nodes (basis, U and the weight updates), so no temporaries of batch size.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np
from numba import njit

from fcservice.control import fobc
from fcservice.control.fobc import fractional_sample, regularised_x_term
from fcservice.control.bc import backstepping_errors, input_rows, subsystem_rows
from fcservice.control.laws import GainError, gain_array, select_axes
from fcservice.control.rbf import RbfLayer, gaussians_into
from fcservice.control.subsystems import SubsystemInputs, axis_indices, nominal_model
from fcservice.control.types import LawDiagnostics, _readable_repr, trusted_record
from fcservice.control.vehicle import NominalVehicle

__all__ = ["NETWORK", "Gains", "NetworkDiagnostics", "State", "basis", "initial_state", "step"]

#: IV.6: the (2, 5, 1) network, centres (c, c) for c in linspace(−3, 3, 5), width b = 1.
NETWORK = RbfLayer.on_diagonal(inputs=2, nodes=5, span=3.0, width=1.0)
#: Network inputs are clamped to the centres' span: the compact set Ω_χ of IV.16.
_SPAN = float(np.max(np.abs(NETWORK.centres)))
# what every step passes to the kernel of NETWORK
_NODES, _CENTRES, _WIDTH = NETWORK.nodes, NETWORK.centres, float(NETWORK.width)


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
    def _kernel_rows(self) -> np.ndarray:
        """The per-subsystem constants stacked in the row order of the `_K_*` indices, shaped
        (rows, 1, n): the kernels' one gains argument ((rows, ..., n) if a gain has batch axes)."""
        fractional = self.fractional
        rows = [
            fractional.c, fractional.c_check, self.alpha, self.rho, self.sign_width,
            self.gamma_f, self.gamma_g, self.sigma_f, self.sigma_g, self.rho_f, self.rho_g,
            self.g_floor_factor, self.weight_bound, self.robust_bound,
            self.input_scale[..., 0], self.input_scale[..., 1],
            fractional.eta1, fractional.eta2, fractional.epsilon,
        ]
        stacked = np.stack(np.broadcast_arrays(*rows))
        stacked.setflags(write=False)  # read-only like every gain (and one array type for the kernels)
        return stacked[:, None, :] if stacked.ndim == 2 else stacked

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
    shape = inputs.shape
    constants, gain_runs = _gain_rows(gains, shape)
    runs, n = _runs_of(shape), shape[-1]
    h = np.empty(shape + (NETWORK.nodes,))
    _basis_kernel(
        input_rows(inputs.x1, runs), input_rows(inputs.x2, runs), constants, gain_runs,
        gains.normalised_basis, NETWORK.centres, NETWORK.width, _SPAN, h.reshape(runs, n, -1),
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


def step(gains: Gains, state: State, inputs: SubsystemInputs, dt: float) -> tuple[State, np.ndarray, NetworkDiagnostics]:
    """One sample of IV.23–IV.29 (with FOBC's Q, Q̇, X)."""
    shape = inputs.shape
    constants, gain_runs = _gain_rows(gains, shape)
    runs, n, nodes = math.prod(shape[:-1]), shape[-1], _NODES
    weight_shape = shape + (nodes,)
    if not (state.eps_f.shape == state.eps_g.shape == shape
            and state.pi_f.shape == state.pi_g.shape == state.pi_f0.shape == state.pi_g0.shape == weight_shape):
        state = _broadcast_state(state, shape, weight_shape)
    fo_state, operator_arguments = fobc.operator_arguments(gains.fractional, state.fractional, inputs, dt, runs)
    x1, x2, yd, yd_dot, yd_ddot, _, g_nominal = subsystem_rows(inputs, runs)
    if len(shape) == 1:  # one vehicle: the cheapest views as (1, n) and (1, n, m) rows
        memory = (state.eps_f[None], state.eps_g[None], state.pi_f[None], state.pi_g[None], state.pi_f0[None],
                  state.pi_g0[None])
    else:
        memory = (input_rows(state.eps_f, runs), input_rows(state.eps_g, runs), _weight_rows(state.pi_f, runs),
                  _weight_rows(state.pi_g, runs), _weight_rows(state.pi_f0, runs), _weight_rows(state.pi_g0, runs))
    per_run = np.empty((_OUTPUTS,) + shape)
    weights = np.empty((2,) + weight_shape)
    _step_kernel(
        x1, x2, yd, yd_dot, yd_ddot, g_nominal, gains.fractional.fractional_active, *operator_arguments, *memory,
        constants, gain_runs, gains.normalised_basis, _CENTRES, _WIDTH, _SPAN, float(dt),
        per_run.reshape(_OUTPUTS, runs, n), weights.reshape(2, runs, n, nodes),
    )
    u, f_hat, g_hat, eps_f, eps_g, norm = per_run
    new_state = trusted_record(State, fractional=fo_state, pi_f=weights[0], pi_g=weights[1], pi_f0=state.pi_f0,
                               pi_g0=state.pi_g0, eps_f=eps_f, eps_g=eps_g)
    return new_state, u, trusted_record(NetworkDiagnostics, adaptive_norm=norm, f_hat=f_hat, g_hat=g_hat)


def _weight_rows(weights: np.ndarray, runs: int) -> np.ndarray:
    """Network weights (..., n, m) as the kernel's (runs, n, m) (a view when contiguous)."""
    if weights.ndim == 2:
        return weights[None]
    return np.ascontiguousarray(weights).reshape((runs,) + weights.shape[-2:])


# Rows of Gains._kernel_rows.
(_K_C, _K_C_CHECK, _K_ALPHA, _K_RHO, _K_SIGN_WIDTH, _K_GAMMA_F, _K_GAMMA_G, _K_SIGMA_F, _K_SIGMA_G,
 _K_RHO_F, _K_RHO_G, _K_G_FLOOR, _K_WEIGHT_BOUND, _K_ROBUST_BOUND, _K_SCALE_X1, _K_SCALE_X2,
 _K_ETA1, _K_ETA2, _K_EPSILON) = range(19)
# Rows of the step kernel's per-run output: u, F̂, Ĝ, ε̂_F, ε̂_G, the adaptive norm.
_OUTPUTS = 6


def _runs_of(shape: tuple[int, ...]) -> int:
    return math.prod(shape[:-1])


def _broadcast_state(state: State, shape: tuple[int, ...], weight_shape: tuple[int, ...]) -> State:
    """The state's arrays broadcast to the runs of `shape`, as numpy's broadcasting allowed a
    state from runs shaped otherwise (a single run's state for many runs, say)."""
    def spread(x: np.ndarray, to: tuple[int, ...]) -> np.ndarray:
        return np.array(np.broadcast_to(x, to), dtype=float)

    return State(
        state.fractional, spread(state.pi_f, weight_shape), spread(state.pi_g, weight_shape),
        spread(state.pi_f0, weight_shape), spread(state.pi_g0, weight_shape),
        spread(state.eps_f, shape), spread(state.eps_g, shape),
    )


def _gain_rows(gains: Gains, shape: tuple[int, ...]) -> tuple[np.ndarray, int]:
    """Gains._kernel_rows (rows, gain runs, n) and the gain runs: 1, or every run of `shape`
    where a gain has batch axes."""
    constants = gains._kernel_rows
    if constants.ndim == 3 and constants.shape[1] == 1:
        return constants, 1
    rows = constants.shape[0]
    constants = np.array(np.broadcast_to(constants, (rows,) + shape)).reshape(rows, -1, shape[-1])
    constants.setflags(write=False)
    return constants, constants.shape[1]


@njit(cache=True, inline="always")
def _maximum(a: float, b: float) -> float:
    # np.maximum's NaN propagation
    return a if (a >= b or a != a) else b


@njit(cache=True, inline="always")
def _minimum(a: float, b: float) -> float:
    return a if (a <= b or a != a) else b


@njit(cache=True, inline="always")
def _subsystem_basis(
    x1: float, x2: float, scale_x1: float, scale_x2: float, normalised: bool,
    centres: np.ndarray, width: float, span: float, chi: np.ndarray, h: np.ndarray,
) -> None:
    """H(χ) into h: χ scaled and clamped to the centres' span (Ω_χ of IV.16), optionally H/ΣH."""
    chi[0] = _minimum(_maximum(x1 / scale_x1, -span), span)
    chi[1] = _minimum(_maximum(x2 / scale_x2, -span), span)
    gaussians_into(chi, centres, width, h)
    if normalised:
        total = 0.0
        for j in range(h.shape[0]):
            total += h[j]
        for j in range(h.shape[0]):
            h[j] /= total


@njit(cache=True)
def _basis_kernel(
    x1: np.ndarray, x2: np.ndarray, constants: np.ndarray, gain_runs: int, normalised: bool,
    centres: np.ndarray, width: float, span: float, out: np.ndarray,
) -> None:
    chi = np.empty(2)
    for r in range(x1.shape[0]):
        g = r % gain_runs
        for i in range(x1.shape[1]):
            _subsystem_basis(x1[r, i], x2[r, i], constants[_K_SCALE_X1, g, i], constants[_K_SCALE_X2, g, i],
                             normalised, centres, width, span, chi, out[r, i])


@njit(cache=True)
def _step_kernel(
    x1: np.ndarray, x2: np.ndarray, yd: np.ndarray, yd_dot: np.ndarray, yd_ddot: np.ndarray,
    g_nominal: np.ndarray, active: bool, regularised: bool, origin: np.ndarray, fade: float, fade_rate: float,
    gain: np.ndarray, b0: np.ndarray, b1: np.ndarray, a1: np.ndarray, sections: np.ndarray,
    fractional_origin: np.ndarray, new_sections: np.ndarray,
    eps_f: np.ndarray, eps_g: np.ndarray,
    pi_f: np.ndarray, pi_g: np.ndarray, pi_f0: np.ndarray, pi_g0: np.ndarray,
    constants: np.ndarray, gain_runs: int, normalised: bool, centres: np.ndarray, width: float,
    span: float, dt: float, per_run: np.ndarray, weights: np.ndarray,
) -> None:
    nodes = centres.shape[0]
    chi = np.empty(2)
    h = np.empty(nodes)
    new_f = np.empty(nodes)
    new_g = np.empty(nodes)
    for r in range(x1.shape[0]):
        g = r % gain_runs
        for i in range(x1.shape[1]):
            # FOBC's fractional terms (as in ``fobc._step_kernel``), 0 without them (NNBC)
            fo = fo_dot = d_q_e1 = d_r_e1 = x_term = 0.0
            if active:
                fo, fo_dot, d_q_e1, d_r_e1 = fractional_sample(
                    r, i, constants[_K_ETA1, g, i], constants[_K_ETA2, g, i],
                    yd[r, i] - x1[r, i] - origin[r, i] * fade, yd_dot[r, i] - x2[r, i] - origin[r, i] * fade_rate,
                    gain, b0, b1, a1, sections, fractional_origin, new_sections,
                )
            e1, _, e2, q_dot = backstepping_errors(
                constants[_K_C, g, i], x1[r, i], x2[r, i], yd[r, i], yd_dot[r, i], yd_ddot[r, i], fo, fo_dot
            )
            if active and regularised:
                x_term = regularised_x_term(e1, e2, constants[_K_ETA1, g, i], constants[_K_ETA2, g, i],
                                            constants[_K_EPSILON, g, i], d_q_e1, d_r_e1)
            _subsystem_basis(x1[r, i], x2[r, i], constants[_K_SCALE_X1, g, i], constants[_K_SCALE_X2, g, i],
                             normalised, centres, width, span, chi, h)
            g_min = constants[_K_G_FLOOR, g, i] * abs(g_nominal[r, i])
            f_hat = 0.0  # IV.18
            g_sum = 0.0  # IV.19
            for j in range(nodes):
                f_hat += pi_f[r, i, j] * h[j]
                g_sum += pi_g[r, i, j] * h[j]
            g_hat = _maximum(g_sum, g_min)
            k = g_hat / (g_hat * g_hat + constants[_K_ALPHA, g, i])
            u_nn = k * (-f_hat + e1 - constants[_K_C_CHECK, g, i] * e2 + x_term + q_dot)  # IV.24
            # sosmc.smooth_sign: tanh(e2/φ), sgn where φ = 0
            phi = constants[_K_SIGN_WIDTH, g, i]
            sign = math.tanh(e2 / phi) if phi > 0.0 else np.sign(e2)
            e2_u_nn = e2 * u_nn
            u_rob = k * (-constants[_K_RHO, g, i] * e2 - (eps_f[r, i] + eps_g[r, i] * abs(u_nn)) * sign)  # IV.25
            per_run[0, r, i] = u_nn + u_rob  # IV.23
            per_run[1, r, i] = f_hat
            per_run[2, r, i] = g_hat

            rate_f = dt * constants[_K_GAMMA_F, g, i]
            rate_g = dt * constants[_K_GAMMA_G, g, i]
            sigma_f = constants[_K_SIGMA_F, g, i]
            sigma_g = constants[_K_SIGMA_G, g, i]
            lifted = 0.0
            h2 = 0.0
            for j in range(nodes):
                # IV.26–IV.27 (corrected), leaking towards π̂_0
                new_f[j] = pi_f[r, i, j] + rate_f * (e2 * h[j] - sigma_f * (pi_f[r, i, j] - pi_f0[r, i, j]))
                new_g[j] = pi_g[r, i, j] + rate_g * (e2_u_nn * h[j] - sigma_g * (pi_g[r, i, j] - pi_g0[r, i, j]))
                lifted += new_g[j] * h[j]
                h2 += h[j] * h[j]
            # Projection Ĝ ≥ G_min at the current χ: the smallest weight change along H that lifts Ĝ.
            lift = _maximum(g_min - lifted, 0.0) / _maximum(h2, 1e-300)
            for j in range(nodes):
                new_g[j] = new_g[j] + lift * h[j]
            # The norm bound has the last word (where H is tiny the projection's step is large);
            # Ĝ is floored at G_min where it is used anyway.
            bound = constants[_K_WEIGHT_BOUND, g, i]
            squares_f = 0.0
            squares_g = 0.0
            for j in range(nodes):
                squares_f += new_f[j] * new_f[j]
                squares_g += new_g[j] * new_g[j]
            shrink_f = _minimum(1.0, bound / _maximum(math.sqrt(squares_f), 1e-300))
            shrink_g = _minimum(1.0, bound / _maximum(math.sqrt(squares_g), 1e-300))
            squares_f = 0.0
            squares_g = 0.0
            for j in range(nodes):
                bounded_f = new_f[j] * shrink_f
                bounded_g = new_g[j] * shrink_g
                weights[0, r, i, j] = bounded_f
                weights[1, r, i, j] = bounded_g
                squares_f += bounded_f * bounded_f
                squares_g += bounded_g * bounded_g
            norm2 = squares_f + squares_g
            robust_bound = constants[_K_ROBUST_BOUND, g, i]
            new_eps_f = _minimum(eps_f[r, i] + dt * constants[_K_RHO_F, g, i] * abs(e2), robust_bound)  # IV.28
            new_eps_g = _minimum(eps_g[r, i] + dt * constants[_K_RHO_G, g, i] * abs(e2_u_nn), robust_bound)  # IV.29
            per_run[3, r, i] = new_eps_f
            per_run[4, r, i] = new_eps_g
            per_run[5, r, i] = math.sqrt(norm2 + new_eps_f * new_eps_f + new_eps_g * new_eps_g)
