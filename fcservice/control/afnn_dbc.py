"""AFNN-DBC — adaptive fuzzy-neural decentralised backstepping (III.11, III.21–III.30).

Per subsystem, with e1 = y_d − x1 (``controllers.md``):

    Q  = ẏ_d + λ1 e1,   e2 = x2 − Q                                              (III.11, III.13)
    U  = −λ2 e2 − (1/(2τ²)) e2 π̂ Φᵀ(X)Φ(X)  [+ U_nominal]                         (III.29)
    π̂̇ = (γ/(2τ²)) e2² Φᵀ(X)Φ(X) − γ σ π̂                                          (III.30)
    X  = [x1, x2, y_d, ẏ_d, ÿ_d],   Φ = [fuzzy basis ; RBF basis]                  (III.22)

The fuzzy part is the 25-rule product basis of the five III.2.4 sets on x1 × x2 (III.23); the
RBF part five Gaussians on X with centres c·1, c in linspace(−3, 3, 5), width 0.03 (III.24).
π̂ is one scalar per subsystem, the estimate of ‖W‖²/G: the network's weights are never formed,
only the bound ‖W‖‖Φ‖ (III.35) is, which is what makes the law cheap.

The thesis law uses no model: the network absorbs h = F − ÿ_d − e1 − λ1 ė1 (III.33). Ours, as
a documented option (``nominal_feedforward`` ν ∈ [0, 1]): U_nominal = ν (−F + e1 + ÿ_d + λ1 ė1)/G
with the nominal F, G, i.e. BC's model part, so the network only has to dominate the residual
(ν = 0 is III.29 verbatim). Without it a pure −λ2 e2 cannot hold gravity on z.

Guard (ours, None = off): π̂ ≤ ``pi_max``. The gain (1/(2τ²)) π̂ ΦᵀΦ is a high gain; in discrete
time the loop is stable only while G dt (λ2 + π̂ΦᵀΦ/(2τ²)) < 2, which the thesis's τ = 0.0017
(1/(2τ²) ≈ 1.7e5) breaks within a sample; ``stable_pi_max`` gives the bound that keeps it.
Discretisation: forward Euler on π̂. π̂ has no role as an offset, so there is nothing to make a
switch bumpless with: ``initial_state`` starts π̂ at ``pi_initial``.

``step`` is one numba kernel call: per run and subsystem it evaluates ΦᵀΦ from the scalar cores
of ``fuzzy`` and ``rbf`` and the law in scalar code, with no temporaries of batch size.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numba import njit

from fcservice.control.fuzzy import MembershipFunctions, normalised_norm2, product_basis
from fcservice.control.kernel_arrays import flat, gain_layout, gain_stack, gains_for, input_flats
from fcservice.control.laws import AxisGains, gain_array
from fcservice.control.rbf import RbfLayer, RbfParameterError, gaussians_into, rbf_basis
from fcservice.control.subsystems import SubsystemInputs, authority_ratio, hover_input_gains
from fcservice.control.types import LawDiagnostics, _readable_repr, trusted_record
from fcservice.control.vehicle import NominalVehicle

__all__ = ["Gains", "State", "AfnnDiagnostics", "initial_state", "step", "basis", "stable_pi_max"]


#: The per-subsystem gains the kernels read, by name (``kernel_arrays.gain_layout``): the one list.
_GAINS = gain_layout(
    "lambda1",
    "lambda2",
    "gamma",
    "inv_2tau2",
    "sigma",
    "nominal_feedforward",
    "pi_max",
    "scale_x1",
    "scale_x2",
    "scale_yd",
    "scale_yd_dot",
    "scale_yd_ddot",
)


@dataclass(frozen=True, eq=False, repr=False)
class Gains(AxisGains):
    """Per-subsystem arrays (n,) in AXES order, plus the network.

    lambda1, lambda2 (backstepping gains), gamma γ, tau τ, sigma σ (III.29–III.30),
    pi_initial (π̂ at start, ≥ 0), nominal_feedforward ν (0..1, see module doc), pi_max (guard,
    None = off). membership: the fuzzy sets on x1 and x2; rbf: the RBF layer on X (5 inputs).
    """

    lambda1: np.ndarray
    lambda2: np.ndarray
    gamma: np.ndarray
    tau: np.ndarray
    sigma: np.ndarray
    pi_initial: np.ndarray
    nominal_feedforward: np.ndarray
    pi_max: np.ndarray | None = None
    membership: MembershipFunctions = field(default_factory=MembershipFunctions.thesis)
    rbf: RbfLayer = field(default_factory=lambda: RbfLayer.on_diagonal(5, 5, 3.0, width=0.03))

    def __post_init__(self) -> None:
        for name in ("lambda1", "lambda2", "gamma", "tau", "sigma"):
            object.__setattr__(self, name, gain_array(name, getattr(self, name)))
        for name in ("pi_initial", "nominal_feedforward"):
            object.__setattr__(self, name, gain_array(name, getattr(self, name), positive=False))
        if self.pi_max is not None:
            object.__setattr__(self, "pi_max", gain_array("pi_max", self.pi_max))

    @cached_property
    def inv_2tau2(self) -> np.ndarray:
        """1/(2τ²), the gain of III.29–III.30 (derived once per gains: the fields are frozen)."""
        return 1.0 / (2.0 * self.tau**2)

    @cached_property
    def kernel_gains(self) -> np.ndarray:
        """The kernel's gain stack (``kernel_arrays.gain_stack`` in ``_GAINS``'s layout): per subsystem λ1, λ2, γ,
        1/(2τ²), σ, ν, pi_max (+inf when off), and the RBF input scale of each signal of X."""
        if self.rbf.inputs != _NETWORK_INPUTS:
            raise RbfParameterError(
                f"the AFNN-DBC network takes X = [x1, x2, yd, yd_dot, yd_ddot]: it needs {_NETWORK_INPUTS} "
                f"inputs, this RBF layer has {self.rbf.inputs}"
            )
        scale = np.broadcast_to(self.rbf.input_scale, np.shape(self.rbf.input_scale)[:-1] + (_NETWORK_INPUTS,))
        return gain_stack(
            _GAINS,
            lambda1=self.lambda1,
            lambda2=self.lambda2,
            gamma=self.gamma,
            inv_2tau2=self.inv_2tau2,
            sigma=self.sigma,
            nominal_feedforward=self.nominal_feedforward,
            pi_max=np.inf if self.pi_max is None else self.pi_max,
            scale_x1=scale[..., 0],
            scale_x2=scale[..., 1],
            scale_yd=scale[..., 2],
            scale_yd_dot=scale[..., 3],
            scale_yd_ddot=scale[..., 4],
        )

    @classmethod
    def thesis(cls, vehicle: NominalVehicle | None = None) -> Gains:
        """III.2.4 verbatim for φ, θ, ψ: λ1 = 1, 0.9, 0.6; λ2 = 0.3, 0.6, 0.5; γ = 1;
        τ = 0.0017; σ = 1; no model (ν = 0). These are the thesis vehicle's; on another
        `vehicle` λ2 and γ are divided by its authority ratio r = G/G_thesis
        (``subsystems.authority_ratio``: λ2 G and the π̂ loop stay what they are on the thesis
        vehicle; r = 1 exactly there, so the numbers are verbatim).

        Ours for x, y, z (the thesis has none): λ1 = 1; λ2 = 6 so that G λ2 ≈ 9.2/s as for
        roll (G_x = 1/m is 20 times smaller than G_φ = l/I_x); γ, τ, σ as for the attitude;
        ν = 1 (gravity is fed forward from the nominal model). π̂(0) = 0, no guard.
        Unstable at 250 Hz: from chapter III's 1 rad step it diverges within two samples
        (``test_afnn_dbc.py``); at hover, where e2 ≈ 0, π̂ barely moves and it flies.
        """
        ratio = authority_ratio(vehicle if vehicle is not None else NominalVehicle())
        return cls(
            lambda1=np.array([1.0, 1.0, 1.0, 1.0, 0.9, 0.6]),
            lambda2=np.array([6.0, 6.0, 6.0, 0.3, 0.6, 0.5]) / ratio,
            gamma=1.0 / ratio,
            tau=np.array(0.0017),
            sigma=np.array(1.0),
            pi_initial=np.array(0.0),
            nominal_feedforward=np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0]),
        )

    @classmethod
    def tuned(cls, vehicle: NominalVehicle | None = None) -> Gains:
        """Ours, for this plant at 250 Hz: with ν = 1 the loop without π̂ is BC with Č = λ2 G, so
        λ1 and λ2 G (G: `vehicle`'s at hover) are BC's tuned C, Č; τ, σ and the guard pi_max
        as chosen in ``docs/tuning.md``, AFNN-DBC; γ = 5 on the thesis vehicle, divided by the
        authority ratio elsewhere (π̂ ∝ 1/G, as λ2), so the π̂ loop keeps its rate."""
        vehicle = vehicle if vehicle is not None else NominalVehicle()
        c_check = np.array([2.0, 2.0, 3.0, 14.0, 14.0, 6.0])
        lambda2 = c_check / hover_input_gains(vehicle)
        tau = 0.1
        extra_gain_factor = np.array([0.5, 0.5, 0.5, 1.9, 1.9, 1.9])
        return cls(
            lambda1=np.array([1.5, 1.5, 2.0, 10.0, 10.0, 4.0]),
            lambda2=lambda2,
            gamma=5.0 / authority_ratio(vehicle),
            tau=np.array(tau),
            sigma=np.array(0.2),
            pi_initial=np.array(0.0),
            nominal_feedforward=np.array(1.0),
            pi_max=extra_gain_factor * lambda2 * 2.0 * tau**2,
        )


@dataclass(frozen=True, eq=False, repr=False)
class State:
    """pi_hat (…, n): the scalar estimate π̂ of ‖W‖²/G per subsystem."""

    pi_hat: np.ndarray

    __repr__ = _readable_repr


@dataclass(frozen=True, eq=False, repr=False)
class AfnnDiagnostics(LawDiagnostics):
    """LawDiagnostics (adaptive_norm = |π̂|) plus robust_gain (…, n) = π̂ΦᵀΦ/(2τ²), the
    adaptive part of the feedback gain on e2, and pi_clipped (…, n), True where pi_max bit."""

    robust_gain: np.ndarray
    pi_clipped: np.ndarray

    __repr__ = _readable_repr


_NETWORK_INPUTS = 5


def basis(gains: Gains, inputs: SubsystemInputs) -> np.ndarray:
    """Φ(X) (…, n, 30): the 25 fuzzy rules on (x1, x2) then the 5 RBF nodes on X (III.22–III.24)."""
    fuzzy = product_basis(gains.membership, inputs.x1, gains.membership, inputs.x2)
    network_input = np.empty(inputs.shape + (_NETWORK_INPUTS,))
    for column, signal in enumerate((inputs.x1, inputs.x2, inputs.yd, inputs.yd_dot, inputs.yd_ddot)):
        network_input[..., column] = signal
    return np.concatenate([fuzzy, rbf_basis(gains.rbf, network_input)], axis=-1)


def stable_pi_max(gains: Gains, g_nominal: np.ndarray, phi_norm2: float | np.ndarray, dt: float) -> np.ndarray:
    """The π̂ above which the e2 loop of III.29 is unstable in discrete time.

    Near the sliding of e2 the loop is e2[k+1] ≈ (1 − G dt k_e2) e2[k] with
    k_e2 = λ2 + π̂ ΦᵀΦ/(2τ²); it needs G dt k_e2 < 2.
    """
    bound: np.ndarray = (2.0 / (g_nominal * dt) - gains.lambda2) * 2.0 * gains.tau**2 / phi_norm2
    return bound


def initial_state(gains: Gains, inputs: SubsystemInputs, previous_u: np.ndarray) -> State:
    """π̂ = pi_initial; the law has no integrator to carry ``previous_u`` (see module doc)."""
    return State(pi_hat=np.broadcast_to(gains.pi_initial, inputs.shape).copy())


def step(gains: Gains, state: State, inputs: SubsystemInputs, dt: float) -> tuple[State, np.ndarray, AfnnDiagnostics]:
    """One sample of III.29 (with the optional nominal part) and III.30."""
    shape = inputs.shape
    pi_hat = state.pi_hat
    stack = gains.kernel_gains
    if pi_hat.shape != shape or stack.shape[:-1] not in (shape[-1:], shape):
        # π̂ or gains with batch axes of their own: everything broadcast to one shape (…, n)
        shape = np.broadcast_shapes(shape, pi_hat.shape, stack.shape[:-1])
        inputs = SubsystemInputs(
            *(
                np.array(np.broadcast_to(x, shape), dtype=float)
                for x in (
                    inputs.x1,
                    inputs.x2,
                    inputs.yd,
                    inputs.yd_dot,
                    inputs.yd_ddot,
                    inputs.f_nominal,
                    inputs.g_nominal,
                )
            )
        )
        pi_hat = np.array(np.broadcast_to(pi_hat, shape), dtype=float)
    results = np.empty((4,) + shape)  # π̂, U, robust gain, adaptive norm
    pi_clipped = np.empty(shape, dtype=bool)
    one_vehicle = len(shape) == 1
    _step_kernel(
        gains_for(stack, shape),
        *gains.membership.kernel_args,
        gains.rbf.centres,
        float(gains.rbf.width),
        float(dt),
        *input_flats(inputs),
        flat(pi_hat, pi_hat.shape),
        results if one_vehicle else results.reshape(4, -1),
        pi_clipped if one_vehicle else pi_clipped.reshape(-1),
    )
    new_pi_hat, u, robust_gain, adaptive_norm = results
    diagnostics = trusted_record(
        AfnnDiagnostics, adaptive_norm=adaptive_norm, robust_gain=robust_gain, pi_clipped=pi_clipped
    )
    return trusted_record(State, pi_hat=new_pi_hat), u, diagnostics


@njit(cache=True, inline="always")
def basis_norm2(
    centres: np.ndarray,
    std: float,
    shoulders: bool,
    left: float,
    right: float,
    slope: float,
    low: float,
    high: float,
    rbf_centres: np.ndarray,
    rbf_width: float,
    x: np.ndarray,
    nodes: np.ndarray,
) -> float:
    """ΦᵀΦ of Φ = [fuzzy basis on (x1, x2) ; RBF basis on X] (III.22–III.24), X = x already
    divided by its input scale. Φ itself is never formed: the fuzzy part's ΦᵀΦ is that of the
    rules on x1 times that of the rules on x2 (III.23 factors)."""
    fuzzy = normalised_norm2(centres, std, shoulders, left, right, slope, low, high, x[5]) * normalised_norm2(
        centres, std, shoulders, left, right, slope, low, high, x[6]
    )
    gaussians_into(x[:5], rbf_centres, rbf_width, nodes)
    network = 0.0
    for j in range(nodes.shape[0]):
        network += nodes[j] * nodes[j]
    return fuzzy + network


@njit(cache=True)
def _step_kernel(
    gains: np.ndarray,
    centres: np.ndarray,
    std: float,
    shoulders: bool,
    left: float,
    right: float,
    slope: float,
    low: float,
    high: float,
    rbf_centres: np.ndarray,
    rbf_width: float,
    dt: float,
    x1: np.ndarray,
    x2: np.ndarray,
    yd: np.ndarray,
    yd_dot: np.ndarray,
    yd_ddot: np.ndarray,
    f_nominal: np.ndarray,
    g_nominal: np.ndarray,
    pi_hat: np.ndarray,
    results: np.ndarray,
    pi_clipped: np.ndarray,
) -> None:
    """Writes results (4, size): π̂, U, the robust gain π̂ΦᵀΦ/(2τ²), |π̂|; pi_clipped (size,)."""
    # X scaled for the RBF layer (5), then the fuzzy inputs x1, x2 as they are
    x = np.empty(rbf_centres.shape[1] + 2)
    nodes = np.empty(rbf_centres.shape[0])
    for k in range(x1.shape[0]):
        p = gains[k % gains.shape[0]]
        e1 = yd[k] - x1[k]
        e1_dot = yd_dot[k] - x2[k]
        e2 = x2[k] - (yd_dot[k] + p[_GAINS.lambda1] * e1)  # III.11, III.13
        x[0], x[1], x[2] = (
            x1[k] / p[_GAINS.scale_x1],
            x2[k] / p[_GAINS.scale_x2],
            yd[k] / p[_GAINS.scale_yd],
        )  # X (III.22)
        x[3], x[4] = yd_dot[k] / p[_GAINS.scale_yd_dot], yd_ddot[k] / p[_GAINS.scale_yd_ddot]
        x[5], x[6] = x1[k], x2[k]
        phi_norm2 = basis_norm2(
            centres, std, shoulders, left, right, slope, low, high, rbf_centres, rbf_width, x, nodes
        )
        robust_gain = p[_GAINS.inv_2tau2] * pi_hat[k] * phi_norm2
        model = (-f_nominal[k] + e1 + yd_ddot[k] + p[_GAINS.lambda1] * e1_dot) / g_nominal[k]
        u = -p[_GAINS.lambda2] * e2 - robust_gain * e2 + p[_GAINS.nominal_feedforward] * model  # III.29
        pi_next = pi_hat[k] + dt * p[_GAINS.gamma] * (
            p[_GAINS.inv_2tau2] * (e2 * e2) * phi_norm2 - p[_GAINS.sigma] * pi_hat[k]
        )  # III.30
        clipped = pi_next > p[_GAINS.pi_max]
        if clipped:
            pi_next = p[_GAINS.pi_max]
        results[0, k] = pi_next
        results[1, k] = u
        results[2, k] = robust_gain
        results[3, k] = abs(pi_next)
        pi_clipped[k] = clipped
