"""NNFOBC's numbers (``nnfobc``): the gain layout its kernels read, one small helper per
equation (``controllers.md`` IV.18–IV.29), and the two kernels, `basis_kernel` (H(χ)) and
`step_kernel` (one sample of IV.23–IV.29 per run and subsystem, FOBC's fractional terms first).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from fcservice.control.bc import backstepping_bracket, backstepping_errors
from fcservice.control.fobc import fractional_terms_at, regularised_x_term
from fcservice.control.kernel_arrays import gain_layout
from fcservice.control.rbf import gaussians_into, network_output
from fcservice.control.sosmc import smooth_sign

__all__ = ["GAINS", "basis_kernel", "step_kernel"]

#: The per-subsystem gains the kernels read, by name (``kernel_arrays.gain_layout``): the one list.
GAINS = gain_layout(
    "c",
    "c_check",
    "eta1",
    "eta2",
    "epsilon",
    "alpha",
    "rho",
    "sign_width",
    "gamma_f",
    "gamma_g",
    "sigma_f",
    "sigma_g",
    "rho_f",
    "rho_g",
    "g_floor_factor",
    "weight_bound",
    "g_weight_bound",
    "robust_bound",
    "scale_x1",
    "scale_x2",
)


# The equations, one scalar helper each (``controllers.md`` IV.18–IV.29), for the kernels below.


@njit(cache=True, inline="always")
def network_inputs(x1: float, x2: float, scale_x1: float, scale_x2: float, span: float, chi: np.ndarray) -> None:
    """χ = [x1, x2] / input_scale clamped to the centres' span (the compact set Ω_χ of IV.16)."""
    chi[0] = min(max(x1 / scale_x1, -span), span)  # (a NaN input stays NaN: max/min keep their first)
    chi[1] = min(max(x2 / scale_x2, -span), span)


@njit(cache=True, inline="always")
def network_basis(chi: np.ndarray, normalised: bool, centres: np.ndarray, width: float, h: np.ndarray) -> None:
    """H(χ) (IV.15) into h, divided by ΣH_j when `normalised`."""
    gaussians_into(chi, centres, width, h)
    if normalised:
        total = 0.0
        for j in range(h.shape[0]):
            total += h[j]
        for j in range(h.shape[0]):
            h[j] /= total


@njit(cache=True, inline="always")
def regularised_inverse(g_hat: float, alpha: float) -> float:
    """Ĝ/(Ĝ² + α): 1/Ĝ without its pole at Ĝ = 0 (IV.24–IV.25)."""
    return g_hat / (g_hat * g_hat + alpha)


@njit(cache=True, inline="always")
def robust_term(
    inverse: float, rho: float, e2: float, eps_f: float, eps_g: float, u_nn: float, sign_width: float
) -> float:
    """u_rob = Ĝ/(Ĝ² + α) (−ϱ e2 − (ε̂_F + ε̂_G |u_NN|) sgn(e2)) (IV.25, corrected; sgn smoothed)."""
    return inverse * (-rho * e2 - (eps_f + eps_g * abs(u_nn)) * smooth_sign(e2, sign_width))


@njit(cache=True, inline="always")
def adapted_weights(
    weights: np.ndarray, initial: np.ndarray, rate: float, drive: float, sigma: float, h: np.ndarray, new: np.ndarray
) -> None:
    """One forward-Euler step of π̂̇ = γ (drive·H − σ (π̂ − π̂_0)) into `new`: IV.26 with
    drive = e2, IV.27 with drive = e2 u_NN (corrected, leaking towards π̂_0); rate = γ dt."""
    for j in range(h.shape[0]):
        new[j] = weights[j] + rate * (drive * h[j] - sigma * (weights[j] - initial[j]))


@njit(cache=True, inline="always")
def project_above(weights: np.ndarray, h: np.ndarray, floor: float) -> None:
    """The smallest weight change along H that lifts π̂ᵀH to `floor` (Ĝ ≥ G_min), in place."""
    h2 = 0.0
    for j in range(h.shape[0]):
        h2 += h[j] * h[j]
    lift = max(floor - network_output(weights, h), 0.0) / max(h2, 1e-300)
    for j in range(h.shape[0]):
        weights[j] += lift * h[j]


@njit(cache=True, inline="always")
def bounded_norm(weights: np.ndarray, bound: float, out: np.ndarray) -> float:
    """weights radially projected onto ‖π̂‖ ≤ bound, into `out`; returns ‖out‖²."""
    squares = 0.0
    for j in range(weights.shape[0]):
        squares += weights[j] * weights[j]
    shrink = min(bound / max(math.sqrt(squares), 1e-300), 1.0)  # NaN first: a NaN stays visible
    squares = 0.0
    for j in range(weights.shape[0]):
        out[j] = weights[j] * shrink
        squares += out[j] * out[j]
    return squares


@njit(cache=True, inline="always")
def adapted_robust_gain(eps: float, rate: float, drive: float, bound: float) -> float:
    """ε̂ + dt ρ |drive|, at most `bound`: IV.28 (drive = e2), IV.29 (drive = e2 u_NN); rate = ρ dt."""
    return min(eps + rate * abs(drive), bound)


@njit(cache=True)
def basis_kernel(
    x1: np.ndarray,
    x2: np.ndarray,
    gains: np.ndarray,
    normalised: bool,
    centres: np.ndarray,
    width: float,
    span: float,
    out: np.ndarray,
) -> None:
    chi = np.empty(2)
    for k in range(x1.shape[0]):
        p = gains[k % gains.shape[0]]
        network_inputs(x1[k], x2[k], p[GAINS.scale_x1], p[GAINS.scale_x2], span, chi)
        network_basis(chi, normalised, centres, width, out[k])


@njit(cache=True)
def step_kernel(
    x1: np.ndarray,
    x2: np.ndarray,
    yd: np.ndarray,
    yd_dot: np.ndarray,
    yd_ddot: np.ndarray,
    f_nominal: np.ndarray,
    g_nominal: np.ndarray,
    fractional: bool,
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
    eps_f: np.ndarray,
    eps_g: np.ndarray,
    pi_f: np.ndarray,
    pi_g: np.ndarray,
    pi_f0: np.ndarray,
    pi_g0: np.ndarray,
    gains: np.ndarray,
    normalised: bool,
    centres: np.ndarray,
    width: float,
    span: float,
    dt: float,
    out: np.ndarray,
    weights: np.ndarray,
) -> None:
    """One sample of IV.23–IV.29 per element; writes out (6, size): U, F̂, Ĝ, ε̂_F, ε̂_G, the
    adaptive norm; and weights (2, size, m): the new π̂_F, π̂_G."""
    n = sections.shape[2] // 2 if fractional else 1
    chi = np.empty(2)
    h = np.empty(centres.shape[0])
    new_f = np.empty(centres.shape[0])
    new_g = np.empty(centres.shape[0])
    for k in range(x1.shape[0]):
        p = gains[k % gains.shape[0]]
        # FOBC's Q, Q̇ and X (IV.5–IV.8); without fractional terms (NNBC) Q = ẏ_d + C e1, X = 0
        fo = fo_dot = d_q_e1 = d_r_e1 = x_term = 0.0
        if fractional:
            fo, fo_dot, d_q_e1, d_r_e1 = fractional_terms_at(
                k,
                n,
                p[GAINS.eta1],
                p[GAINS.eta2],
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
        e1, e2, q_dot = backstepping_errors(p[GAINS.c], x1[k], x2[k], yd[k], yd_dot[k], yd_ddot[k], fo, fo_dot)
        if fractional and regularised:
            x_term = regularised_x_term(e1, e2, p[GAINS.eta1], p[GAINS.eta2], p[GAINS.epsilon], d_q_e1, d_r_e1)

        network_inputs(x1[k], x2[k], p[GAINS.scale_x1], p[GAINS.scale_x2], span, chi)
        network_basis(chi, normalised, centres, width, h)
        g_min = p[GAINS.g_floor_factor] * abs(g_nominal[k])
        f_hat = network_output(pi_f[k], h)  # IV.18
        g_hat = max(network_output(pi_g[k], h), g_min)  # IV.19, floored at G_min
        inverse = regularised_inverse(g_hat, p[GAINS.alpha])
        u_nn = inverse * backstepping_bracket(f_hat, e1, e2, p[GAINS.c_check], x_term, q_dot)  # IV.24
        u_rob = robust_term(inverse, p[GAINS.rho], e2, eps_f[k], eps_g[k], u_nn, p[GAINS.sign_width])  # IV.25

        adapted_weights(pi_f[k], pi_f0[k], dt * p[GAINS.gamma_f], e2, p[GAINS.sigma_f], h, new_f)  # IV.26
        adapted_weights(pi_g[k], pi_g0[k], dt * p[GAINS.gamma_g], e2 * u_nn, p[GAINS.sigma_g], h, new_g)  # IV.27
        project_above(new_g, h, g_min)
        # the norm bound has the last word (where H is tiny the projection's step is large);
        # Ĝ is floored at G_min where it is used anyway
        norm2 = bounded_norm(new_f, p[GAINS.weight_bound], weights[0, k]) + bounded_norm(
            new_g, p[GAINS.g_weight_bound], weights[1, k]
        )
        new_eps_f = adapted_robust_gain(eps_f[k], dt * p[GAINS.rho_f], e2, p[GAINS.robust_bound])  # IV.28
        new_eps_g = adapted_robust_gain(eps_g[k], dt * p[GAINS.rho_g], e2 * u_nn, p[GAINS.robust_bound])  # IV.29

        out[0, k] = u_nn + u_rob  # IV.23
        out[1, k], out[2, k] = f_hat, g_hat
        out[3, k], out[4, k] = new_eps_f, new_eps_g
        out[5, k] = math.sqrt(norm2 + new_eps_f * new_eps_f + new_eps_g * new_eps_g)
