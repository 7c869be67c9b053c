"""One step of every law in straightforward numpy, equation by equation, as the kernels'
reference (``../shared/spec/controllers.md``; equation numbers in the comments).

Each ``<law>_step(gains, state, inputs, dt)`` reads the package's ``Gains`` and ``State`` fields
(the data), never its functions, and returns a dict of the quantities the kernel's ``step``
returns: ``u`` and the new state's arrays under their field names. Arrays are (..., n), network
weights (..., n, m); gains (n,) broadcast against them.
"""

from __future__ import annotations

import math

import numpy as np

from fcservice.control.subsystems import SubsystemInputs


def backstepping_errors(c, inputs: SubsystemInputs, fo=0.0, fo_dot=0.0):
    """e1, ė1, e2, Q̇ of the backstepping family (III.7–III.13, IV.5–IV.7)."""
    e1 = inputs.yd - inputs.x1  # III.7
    e1_dot = inputs.yd_dot - inputs.x2  # measured, no numeric derivative
    q = inputs.yd_dot + fo + c * e1  # III.11 / IV.5
    q_dot = inputs.yd_ddot + fo_dot + c * e1_dot  # III.13 / IV.6
    e2 = inputs.x2 - q
    return e1, e1_dot, e2, q_dot


# ---- BC -------------------------------------------------------------------------------------

def bc_step(gains, state, inputs, dt):
    e1, _, e2, q_dot = backstepping_errors(gains.c, inputs)
    u = (-inputs.f_nominal + e1 - gains.c_check * e2 + q_dot) / inputs.g_nominal  # III.19
    return {"u": u}


# ---- fractional operators (Oustaloup, FOMCON form, bilinear) ---------------------------------

def oustaloup_coefficients(alpha: np.ndarray, dt: float, band, order: int):
    """K and the first-order sections' (b0, b1, a1) of s^alpha, alpha (k,): the formula of
    ``controllers.md`` "Fractional operators" written out again."""
    if band is None:
        band = (1e-3, min(300.0, 1.2 / dt))
    low, high = band
    pairs = 2 * order + 1
    k = np.arange(-order, order + 1)
    a = np.asarray(alpha, dtype=float)[:, None]
    zeros = low * (high / low) ** ((k + order + (1.0 - a) / 2.0) / pairs)
    poles = low * (high / low) ** ((k + order + (1.0 + a) / 2.0) / pairs)
    c = 2.0 / dt  # bilinear: s -> c (1 - z^-1)/(1 + z^-1)
    return high ** np.asarray(alpha, dtype=float), (c + zeros) / (c + poles), (zeros - c) / (c + poles), (poles - c) / (c + poles)


def oustaloup_advance(coefficients, last: np.ndarray, u: np.ndarray):
    """The cascade of sections y_j = b0 u_j + b1 u_j[−1] − a1 y_j[−1], u_0 = u, u_j = y_{j−1},
    on the input u (..., k); `last` (..., k, 2N+2) is the last sample: the sections' inputs and
    the last one's output. Returns (output (..., k), this sample)."""
    gain, b0, b1, a1 = coefficients
    new = np.empty_like(last)
    for j in range(last.shape[-1] - 1):
        new[..., j] = u
        u = b0[:, j] * u + (b1[:, j] * last[..., j] - a1[:, j] * last[..., j + 1])
    new[..., -1] = u
    return gain * u, new


def origin_fade(elapsed: float, time_constant: float):
    """w = (1 + τ) e^−τ and ẇ, τ = elapsed/τ_w: how the Caputo origin e1(t0) fades out (fobc)."""
    tau = elapsed / time_constant
    return (1.0 + tau) * math.exp(-tau), -tau * math.exp(-tau) / time_constant


def fractional_terms(gains, state, inputs, dt):
    """(fo, fo_dot, D^q e1, D^−r e1, X, new operator state) of FOBC (IV.5–IV.8).

    The operators act on e1 − e1(t0) w and ė1 − e1(t0) ẇ (the fading Caputo origin); they are
    D^q (orders q) and D^−r (orders −r), each on both signals."""
    n = inputs.shape[-1]
    e1, e1_dot = inputs.yd - inputs.x1, inputs.yd_dot - inputs.x2
    alpha = np.concatenate([gains.q, -gains.r])  # operator k: q of subsystem k (k < n), −r of k − n
    # the band is fixed at the first step (from its dt when the gains give none); every step
    # discretises that filter at its own dt
    band = gains.band if state.operator is None else state.operator.band
    coefficients = oustaloup_coefficients(alpha, dt, band, gains.order)
    if state.operators is None:
        sections = np.zeros(inputs.shape[:-1] + (2, 2 * n, 2 * gains.order + 2))
        operator_origin = np.zeros(inputs.shape[:-1] + (2, 2 * n))
        origin, elapsed = e1, 0.0
    else:
        lead = inputs.shape[:-1]
        sections = state.operators.sections.reshape(lead + (2, 2 * n, -1))
        operator_origin = state.operators.origin.reshape(lead + (2, 2 * n))
        origin, elapsed = state.origin, state.elapsed + dt
    w, w_dot = origin_fade(elapsed, gains.origin_fade)
    signals = (e1 - origin * w, e1_dot - origin * w_dot)
    outputs, new_sections = [], np.empty_like(sections)
    for s, signal in enumerate(signals):
        both_orders = np.concatenate([signal, signal], axis=-1) - operator_origin[..., s, :]
        y, new_sections[..., s, :, :] = oustaloup_advance(coefficients, sections[..., s, :, :], both_orders)
        outputs.append((y[..., :n], y[..., n:]))
    (d_q_e1, d_r_e1), (d_q_e1_dot, d_r_e1_dot) = outputs
    new_sections = new_sections.reshape(inputs.shape[:-1] + (2, 2, n, -1))  # [signal, order, subsystem, section]
    fo = gains.eta1 * d_q_e1 + gains.eta2 * d_r_e1  # IV.5
    fo_dot = gains.eta1 * d_q_e1_dot + gains.eta2 * d_r_e1_dot  # IV.7
    return fo, fo_dot, d_q_e1, d_r_e1, new_sections, origin, elapsed


def x_term(gains, e1, e2, d_q_e1, d_r_e1):
    """X of IV.8 with e2⁻¹ regularised to e2/(e2² + ε²), or 0 (``x_term="off"``)."""
    if gains.x_term == "off":
        return np.zeros_like(e2)
    return e2 / (e2**2 + gains.epsilon**2) * (gains.eta1 * e1 * d_q_e1 + gains.eta2 * e1 * d_r_e1)


# ---- FOBC -----------------------------------------------------------------------------------

def fobc_step(gains, state, inputs, dt):
    fo, fo_dot, d_q_e1, d_r_e1, sections, origin, elapsed = fractional_terms(gains, state, inputs, dt)
    e1, _, e2, q_dot = backstepping_errors(gains.c, inputs, fo, fo_dot)
    x = x_term(gains, e1, e2, d_q_e1, d_r_e1)
    u = (-inputs.f_nominal + e1 - gains.c_check * e2 + x + q_dot) / inputs.g_nominal  # IV.8
    return {"u": u, "sections": sections, "origin": origin, "elapsed": elapsed}


# ---- NNBC / NNFOBC --------------------------------------------------------------------------

def rbf_basis(gains, inputs):
    """H(χ) (IV.15): 5 Gaussians with centres (c, c), c in linspace(−3, 3, 5), b = 1, on
    χ = [x1, x2]/input_scale clamped to the centres' span (Ω_χ of IV.16); H/ΣH if normalised."""
    centres = np.linspace(-3.0, 3.0, 5)
    chi = np.stack([inputs.x1 / gains.input_scale[..., 0], inputs.x2 / gains.input_scale[..., 1]], axis=-1)
    chi = np.clip(chi, -3.0, 3.0)
    distance2 = np.sum((chi[..., None, :] - centres[:, None]) ** 2, axis=-1)
    h = np.exp(-distance2 / 2.0)
    return h / np.sum(h, axis=-1, keepdims=True) if gains.normalised_basis else h


def nnfobc_step(gains, state, inputs, dt):
    fractional = gains.fractional
    if fractional.eta1.any() or fractional.eta2.any():
        fo, fo_dot, d_q_e1, d_r_e1, sections, origin, elapsed = fractional_terms(fractional, state.fractional, inputs, dt)
    else:  # NNBC: no operators
        fo = fo_dot = d_q_e1 = d_r_e1 = np.zeros(inputs.shape)
        sections = origin = elapsed = None
    e1, _, e2, q_dot = backstepping_errors(fractional.c, inputs, fo, fo_dot)
    x = x_term(fractional, e1, e2, d_q_e1, d_r_e1)
    h = rbf_basis(gains, inputs)
    f_hat = np.sum(state.pi_f * h, axis=-1)  # IV.18
    g_min = gains.g_min_factor * gains.g0_factor * np.abs(inputs.g_nominal)
    g_hat = np.maximum(np.sum(state.pi_g * h, axis=-1), g_min)  # IV.19, floored at G_min
    k = g_hat / (g_hat**2 + gains.alpha)
    u_nn = k * (-f_hat + e1 - fractional.c_check * e2 + x + q_dot)  # IV.24
    sign = np.where(gains.sign_width > 0.0, np.tanh(e2 / np.where(gains.sign_width > 0, gains.sign_width, 1.0)),
                    np.sign(e2))
    u_rob = k * (-gains.rho * e2 - (state.eps_f + state.eps_g * np.abs(u_nn)) * sign)  # IV.25
    u = u_nn + u_rob  # IV.23
    # IV.26–IV.27 (corrected), forward Euler, leaking towards the initial weights
    pi_f = state.pi_f + dt * gains.gamma_f[..., None] * (e2[..., None] * h - gains.sigma_f[..., None] * (state.pi_f - state.pi_f0))
    pi_g = state.pi_g + dt * gains.gamma_g[..., None] * ((e2 * u_nn)[..., None] * h
                                                         - gains.sigma_g[..., None] * (state.pi_g - state.pi_g0))
    # projection Ĝ ≥ G_min: the smallest change along H that lifts Ĝ(χ) to G_min
    lift = np.maximum(g_min - np.sum(pi_g * h, axis=-1), 0.0) / np.sum(h * h, axis=-1)
    pi_g = pi_g + lift[..., None] * h
    # ‖π̂‖ ≤ weight_bound by radial projection
    pi_f = pi_f * np.minimum(1.0, gains.weight_bound / np.linalg.norm(pi_f, axis=-1))[..., None]
    pi_g = pi_g * np.minimum(1.0, gains.weight_bound / np.linalg.norm(pi_g, axis=-1))[..., None]
    eps_f = np.minimum(state.eps_f + dt * gains.rho_f * np.abs(e2), gains.robust_bound)  # IV.28
    eps_g = np.minimum(state.eps_g + dt * gains.rho_g * np.abs(e2 * u_nn), gains.robust_bound)  # IV.29
    out = {"u": u, "pi_f": pi_f, "pi_g": pi_g, "eps_f": eps_f, "eps_g": eps_g, "f_hat": f_hat, "g_hat": g_hat}
    if sections is not None:
        out.update(sections=sections, origin=origin, elapsed=elapsed)
    return out


# ---- fuzzy sets (III.2.4, III.23, III.56) ----------------------------------------------------

def log_memberships(sets, chi):
    """log μ_j(χ) (..., m): Gaussians exp(−½((χ − c)/σ)²), with the sigmoid shoulders
    1/(1 + exp(±slope (χ − edge))) of III.2.4 when the sets have them. χ is clipped where every
    Gaussian has long underflowed (1e6 σ beyond the outer centres)."""
    chi = np.clip(chi, sets.centres.min() - 1e6 * sets.std, sets.centres.max() + 1e6 * sets.std)
    gaussians = -0.5 * ((chi[..., None] - sets.centres) / sets.std) ** 2
    if sets.shoulders is None:
        return gaussians
    left, right = sets.shoulders
    log_expit = lambda y: -np.logaddexp(0.0, -y)  # noqa: E731  log(1/(1 + e^−y))
    return np.concatenate([log_expit(-sets.shoulder_slope * (chi - left))[..., None], gaussians,
                           log_expit(sets.shoulder_slope * (chi - right))[..., None]], axis=-1)


def normalised(log_degrees):
    """μ_j/Σμ from log-degrees (a softmax: exact where every degree underflows, as it does far
    from the thesis's 0.034-wide sets)."""
    degrees = np.exp(log_degrees - np.max(log_degrees, axis=-1, keepdims=True))
    return degrees / np.sum(degrees, axis=-1, keepdims=True)


def product_basis(sets, x1, x2):
    """Φ_jk = μ_j(x1) μ_k(x2) / Σ_jk μ_j(x1) μ_k(x2) (III.23, III.56), rule j·m + k."""
    b1, b2 = normalised(log_memberships(sets, x1)), normalised(log_memberships(sets, x2))
    return (b1[..., :, None] * b2[..., None, :]).reshape(b1.shape[:-1] + (-1,))


# ---- AFNN-DBC -------------------------------------------------------------------------------

def afnn_dbc_step(gains, state, inputs, dt):
    e1, e1_dot = inputs.yd - inputs.x1, inputs.yd_dot - inputs.x2
    e2 = inputs.x2 - (inputs.yd_dot + gains.lambda1 * e1)  # III.11, III.13
    fuzzy = product_basis(gains.membership, inputs.x1, inputs.x2)  # III.23
    network_input = np.stack([inputs.x1, inputs.x2, inputs.yd, inputs.yd_dot, inputs.yd_ddot], axis=-1)
    network_input = network_input / gains.rbf.input_scale
    distance2 = np.sum((network_input[..., None, :] - gains.rbf.centres) ** 2, axis=-1)
    rbf = np.exp(-distance2 / (2.0 * gains.rbf.width**2))  # III.24
    phi_norm2 = np.sum(fuzzy**2, axis=-1) + np.sum(rbf**2, axis=-1)  # ΦᵀΦ of Φ = [fuzzy; RBF] (III.22)
    inv_2tau2 = 1.0 / (2.0 * gains.tau**2)
    model = (-inputs.f_nominal + e1 + inputs.yd_ddot + gains.lambda1 * e1_dot) / inputs.g_nominal
    u = -gains.lambda2 * e2 - inv_2tau2 * e2 * state.pi_hat * phi_norm2 + gains.nominal_feedforward * model  # III.29
    pi_hat = state.pi_hat + dt * gains.gamma * (inv_2tau2 * e2**2 * phi_norm2 - gains.sigma * state.pi_hat)  # III.30
    if gains.pi_max is not None:
        pi_hat = np.minimum(pi_hat, gains.pi_max)
    return {"u": u, "pi_hat": pi_hat}


# ---- SOSMC / AFCN-CSOSMC --------------------------------------------------------------------

def smooth_sign(value, width):
    """tanh(value/φ) where φ > 0, sgn where φ = 0."""
    return np.where(width > 0.0, np.tanh(value / np.where(width > 0.0, width, 1.0)), np.sign(value))


def sliding_step(gains, state, inputs, dt, f, k2):
    """III.44 and III.60 (+k1 s) with F = f and switching gain k2, clipped with the anti-windup:
    where U is clipped s holds and ∫e is set so that σ = β s (ṡ = 0)."""
    e, e_dot = inputs.yd - inputs.x1, inputs.yd_dot - inputs.x2
    s_dot = gains.k_d * e_dot + gains.k_p * e + gains.k_i * state.integral_e - gains.beta * state.s  # III.44
    bracket = (-gains.beta * s_dot - gains.k_d * f + gains.k_d * inputs.yd_ddot + gains.k_p * e_dot + gains.k_i * e
               + gains.k1 * state.s + k2 * smooth_sign(s_dot, gains.boundary_layer))
    u_wanted = bracket / (gains.k_d * inputs.g_nominal)  # III.60
    if inputs.u_lower is None:
        u = np.clip(u_wanted, -gains.u_max, gains.u_max)
    else:
        u = np.clip(u_wanted, inputs.u_lower, inputs.u_upper)
    clipped = u != u_wanted
    integral_e = np.where(clipped, (gains.beta * state.s - gains.k_d * e_dot - gains.k_p * e) / gains.k_i,
                          state.integral_e + e * dt)
    s = np.where(clipped, state.s, state.s + s_dot * dt)
    return u, s_dot, clipped, integral_e, s


def sosmc_step(gains, state, inputs, dt):
    u, s_dot, _, integral_e, s = sliding_step(gains, state, inputs, dt, inputs.f_nominal, gains.k2)
    return {"u": u, "integral_e": integral_e, "s": s, "s_dot": s_dot}


def chebyshev(chi, scale, order):
    """T_0..T_L of clip(χ/scale, −1, 1) (III.58, corrected recursion)."""
    x = np.clip(chi / scale, -1.0, 1.0)
    terms = [np.ones_like(x), x]
    for _ in range(2, order + 1):
        terms.append(2.0 * x * terms[-1] - terms[-2])
    return np.stack(terms[: order + 1], axis=-1)


def afcn_csosmc_step(gains, state, inputs, dt):
    xi = np.concatenate([product_basis(gains.membership, inputs.x1, inputs.x2),
                         chebyshev(inputs.x1, gains.x1_scale, gains.chebyshev_order),
                         chebyshev(inputs.x2, gains.x2_scale, gains.chebyshev_order)], axis=-1)  # III.55
    f_hat = gains.nominal_prior * inputs.f_nominal + np.sum(state.pi_hat * xi, axis=-1)  # III.54
    u, s_dot, clipped, integral_e, s = sliding_step(gains, state, inputs, dt, f_hat, state.k2_hat)
    learning = ~clipped  # adaptation holds while U is clipped
    pi_dot = -gains.alpha[..., None] * (gains.k_d[..., None] * s_dot[..., None] * xi
                                        + gains.leakage[..., None] * state.pi_hat)  # III.61 (σ-modification)
    pi_hat = state.pi_hat + np.where(learning[..., None], pi_dot, 0.0) * dt
    if gains.pi_max is not None:
        norm = np.linalg.norm(pi_hat, axis=-1)
        pi_hat = pi_hat * (gains.pi_max / np.maximum(norm, gains.pi_max))[..., None]  # radial projection
    k2_hat = state.k2_hat + np.where(learning, gains.delta * np.abs(s_dot), 0.0) * dt  # III.62
    if gains.k2_max is not None:
        k2_hat = np.minimum(k2_hat, gains.k2_max)
    return {"u": u, "integral_e": integral_e, "s": s, "pi_hat": pi_hat, "k2_hat": k2_hat, "s_dot": s_dot}


# ---- PID ------------------------------------------------------------------------------------

def pid_step(gains, state, inputs, dt):
    e1 = inputs.yd - inputs.x1
    setpoint = np.clip(gains.k_outer * e1 + inputs.yd_dot, -gains.inner_limit, gains.inner_limit)  # r
    error = setpoint - inputs.x2  # ε
    # D on the measurement: backward difference of x2, first-order low-pass with cutoff f_c
    time_constant = 1.0 / (2.0 * np.pi * gains.d_cutoff_hz)
    rate = state.x2_rate + dt / (dt + time_constant) * ((inputs.x2 - state.previous_x2) / dt - state.x2_rate)
    raw = gains.k_p * error + state.integral - gains.k_d * rate + inputs.yd_ddot
    if inputs.u_lower is None:
        lower, upper = -gains.output_limit, gains.output_limit
    else:
        lower = inputs.f_nominal + inputs.g_nominal * inputs.u_lower
        upper = inputs.f_nominal + inputs.g_nominal * inputs.u_upper
    accel = np.clip(raw, lower, upper)  # a_d
    held = (accel != raw) & (np.sign(error) == np.sign(raw - accel))  # anti-windup
    integral = np.clip(np.where(held, state.integral, state.integral + gains.k_i * error * dt),
                       -gains.integral_limit, gains.integral_limit)
    u = (accel - inputs.f_nominal) / inputs.g_nominal
    return {"u": u, "integral": integral, "previous_x2": inputs.x2, "x2_rate": rate}


# ---- PX4PID ---------------------------------------------------------------------------------

def px4pid_step(gains, state, inputs, dt):
    """PX4's PositionControl on x, y, z (NWU), the PID cascade on φ, θ, ψ: the module doc's
    equations, vectorised over the runs."""
    x = inputs.select(slice(0, 3))
    xy_speed, up_speed, down_speed, tilt, hover, t_min, t_max, margin, drag = gains.position_limits
    gravity, mass = -x.f_nominal[..., 2], 1.0 / x.g_nominal[..., 0]
    newtons = mass * gravity / hover
    position_part = gains.k_outer[:3] * x.e1
    v_sp = position_part + x.yd_dot
    v0, v1 = position_part[..., :2], x.yd_dot[..., :2]
    over = np.linalg.norm(v_sp[..., :2], axis=-1) > xy_speed
    for r in np.flatnonzero(over):  # the largest feed-forward share within the speed limit
        n0 = np.linalg.norm(v0[r])
        if n0 >= xy_speed:
            v_sp[r, :2] = v0[r] / n0 * xy_speed
        else:
            a, b, c = v1[r] @ v1[r], 2.0 * v0[r] @ v1[r], n0 * n0 - xy_speed**2
            v_sp[r, :2] = v0[r] + (-b + np.sqrt(b * b - 4 * a * c)) / (2 * a) * v1[r]
    v_sp[..., 2] = np.clip(v_sp[..., 2], -down_speed, up_speed)
    error = v_sp - x.x2
    time_constant = 1.0 / (2.0 * np.pi * gains.d_cutoff_hz[:3])
    rate = state.acceleration + dt / (dt + time_constant) * ((x.x2 - state.previous_velocity) / dt - state.acceleration)
    integral = state.integral.copy()
    integral[..., 2] = np.clip(integral[..., 2], -gravity, gravity)
    accel = x.yd_ddot + drag * x.yd_dot + gains.k_p[:3] * error + integral - gains.k_d[:3] * rate
    body = np.stack([accel[..., 0], accel[..., 1], gravity], axis=-1)
    body /= np.linalg.norm(body, axis=-1, keepdims=True)
    limited = body[..., 2] < np.cos(tilt)
    horizontal = np.linalg.norm(body[..., :2], axis=-1, keepdims=True)
    body = np.where(limited[..., None], np.concatenate(
        [np.sin(tilt) * body[..., :2] / np.where(horizontal > 0, horizontal, 1.0),
         np.full(horizontal.shape, np.cos(tilt))], axis=-1), body)
    collective = np.maximum(mass * (accel[..., 2] + gravity) / body[..., 2], t_min * newtons)
    thrust = collective[..., None] * body
    ez = error[..., 2].copy()
    ez[((thrust[..., 2] <= t_min * newtons) & (ez <= 0)) | ((thrust[..., 2] >= t_max * newtons) & (ez >= 0))] = 0.0
    txy = np.linalg.norm(thrust[..., :2], axis=-1)
    top = t_max * newtons
    thrust[..., 2] = np.minimum(thrust[..., 2], np.sqrt(np.maximum(top**2 - np.minimum(txy, margin * newtons)**2, 0)))
    txy_max = np.sqrt(np.maximum(top**2 - thrust[..., 2] ** 2, 0.0))
    cut = txy > txy_max
    thrust[cut, :2] *= (txy_max[cut] / txy[cut])[:, None]
    produced = thrust[..., :2] / mass[..., None]
    wanted = accel[..., :2]
    unproduced = np.where((np.sum(wanted**2, -1) > np.sum(produced**2, -1))[..., None], wanted - produced, 0.0)
    errors = np.concatenate([error[..., :2] - 2.0 / gains.k_p[0] * unproduced, ez[..., None]], axis=-1)
    new_integral = state.integral + gains.k_i[:3] * errors * dt
    new_integral[..., 2] = np.clip(new_integral[..., 2], -gravity, gravity)
    u = np.empty(inputs.shape)
    u[..., :2] = thrust[..., :2]
    u[..., 2] = np.linalg.norm(thrust, axis=-1)
    u[..., 3:] = pid_step(gains.attitude_gains, state.attitude, inputs.select(slice(3, 6)), dt)["u"]
    return {"u": u, "integral": new_integral}


STEPS = {
    "px4pid": px4pid_step,
    "pid": pid_step, "bc": bc_step, "fobc": fobc_step, "nnbc": nnfobc_step, "nnfobc": nnfobc_step,
    "afnn_dbc": afnn_dbc_step, "sosmc": sosmc_step, "afcn_csosmc": afcn_csosmc_step,
}
