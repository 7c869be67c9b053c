"""A closed loop for the law tests: the three attitude subsystems of the thesis model as SISO
double integrators ẋ1 = x2, ẋ2 = F + G U + p(t) (III.4 with the III.5 coupling, Ω_r = 0), the
law at 250 Hz with a zero-order hold, the plant integrated exactly over 1 ms sub-steps (F held
over the control period).

The chapter III cases: a 1 rad step with 6 rad/s² on every axis for 20 < t < 40 (III.2.4
case 1) and sin(2π 0.0955 t) with 3 sin(6t) for t ≥ 20 (III.3.3 scenario 1). The law sees the
nominal F, G only; a case may scale the plant's inertia (its G is then G_nominal/factor).
Several cases run at once on a leading batch axis, which is also a test of the laws'
vectorisation.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields, replace
from types import ModuleType

import numpy as np

from fcservice.control.subsystems import ATTITUDE, SubsystemInputs, nominal_model
from fcservice.control.vehicle import NominalVehicle

RATE_HZ = 250.0
DT = 1.0 / RATE_HZ
NOMINAL = NominalVehicle()
TriplePath = Callable[[float], tuple[float, float, float]]


def step_reference(t: float) -> tuple[float, float, float]:
    return 1.0, 0.0, 0.0


def sine_reference(t: float) -> tuple[float, float, float]:
    w = 2 * np.pi * 0.0955
    return np.sin(w * t), w * np.cos(w * t), -w * w * np.sin(w * t)


def step_disturbance(t: float) -> float:
    return 6.0 if 20.0 < t < 40.0 else 0.0


def sine_disturbance(t: float) -> float:
    return 3.0 * np.sin(6.0 * t) if t >= 20.0 else 0.0


def no_disturbance(t: float) -> float:
    return 0.0


@dataclass(frozen=True)
class Case:
    """A reference and disturbance (the same on φ, θ, ψ), the plant's inertia factor
    (1 + ΔI/I) applied from t = change_from, and the std of white noise on the measured x1, x2."""

    reference: TriplePath
    disturbance: Callable[[float], float]
    inertia_factor: float = 1.0
    change_from: float = 0.0
    noise_std: float = 0.0


STEP = Case(step_reference, step_disturbance)
SINE = Case(sine_reference, sine_disturbance)


@dataclass(frozen=True)
class Run:
    t: np.ndarray  # (k,)
    y: np.ndarray  # (k, B, 3)
    yd: np.ndarray  # (k, B, 3)
    u: np.ndarray  # (k, B, 3)
    adaptive_norm: np.ndarray  # (k, B, 3)
    diverged: np.ndarray  # (B,) bool

    def batch(self, index: slice) -> Run:
        """The runs of some of the batch's cases."""
        return Run(self.t, self.y[:, index], self.yd[:, index], self.u[:, index], self.adaptive_norm[:, index], self.diverged[index])

    def rmse(self, t_from: float = 0.0) -> np.ndarray:
        """(B, 3) RMS tracking error from t_from on."""
        keep = self.t >= t_from
        return np.sqrt(np.mean((self.yd[keep] - self.y[keep]) ** 2, axis=0))

    def chattering(self) -> np.ndarray:
        """(B, 3) mean |ΔU| per second (the chattering index of scenarios.md)."""
        return np.sum(np.abs(np.diff(self.u, axis=0)), axis=0) / (self.t[-1] - self.t[0])


def _model(x1: np.ndarray, x2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pad = np.zeros_like(x1)
    f, g = nominal_model(NOMINAL, np.concatenate([pad, x1], -1), np.concatenate([pad, x2], -1))
    return f[..., ATTITUDE], g[..., ATTITUDE]


def simulate(
    law: ModuleType,
    gains: object,
    cases: Sequence[Case],
    duration: float = 45.0,
    seed: int = 0,
    substeps: int = 4,
    divergence: float = 100.0,
    start: Callable[[object, SubsystemInputs], object] | None = None,
) -> Run:
    """Fly ``law`` with ``gains`` (six-subsystem gains; the attitude ones are used) on ``cases``.

    Measurement noise comes from a Generator seeded with ``seed``. ``start`` makes
    the first law state from (gains, inputs); by default ``law.initial_state`` with U = 0
    before. A case whose |y| exceeds ``divergence`` or whose U is not finite is frozen there
    and reported in ``diverged``.
    """
    rng = np.random.default_rng(seed)
    noise_std = np.array([c.noise_std for c in cases])[:, None]
    noisy = bool(np.any(noise_std > 0.0))
    att_gains = gains.select(ATTITUDE)
    batch = len(cases)
    h = DT / substeps
    steps = int(round(duration * RATE_HZ))
    x1 = np.zeros((batch, 3))
    x2 = np.zeros((batch, 3))
    diverged = np.zeros(batch, dtype=bool)
    out_t, out_y, out_yd, out_u, out_w = [], [], [], [], []
    state = None
    for k in range(steps):
        t = k * DT
        path = np.array([c.reference(t) for c in cases])  # (B, 3 derivatives)
        yd, yd_dot, yd_ddot = (np.repeat(path[:, i : i + 1], 3, axis=1) for i in range(3))
        m1 = x1 + noise_std * rng.standard_normal(x1.shape)
        m2 = x2 + noise_std * rng.standard_normal(x2.shape)
        f_nom, g_nom = _model(m1, m2)
        inputs = SubsystemInputs(m1, m2, yd, yd_dot, yd_ddot, f_nom, g_nom)
        if state is None:
            state = law.initial_state(att_gains, inputs, np.zeros_like(x1)) if start is None else start(att_gains, inputs)
        with np.errstate(over="ignore", invalid="ignore"):
            state, u, diagnostics = law.step(att_gains, state, inputs, DT)
        out_t.append(t)
        out_y.append(x1.copy())
        out_yd.append(yd)
        out_u.append(u)
        out_w.append(diagnostics.adaptive_norm)
        diverged |= ~np.all(np.isfinite(u), axis=-1) | np.any(np.abs(x1) > divergence, axis=-1)
        if np.all(diverged):
            break
        u = np.where(diverged[:, None], 0.0, u)
        factor = np.array([c.inertia_factor if t >= c.change_from else 1.0 for c in cases])[:, None]
        f, g = _model(x1, x2) if noisy else (f_nom, g_nom)
        for j in range(substeps):
            p = np.array([c.disturbance(t + j * h) for c in cases])[:, None]
            a = np.where(diverged[:, None], 0.0, f + g / factor * u + p)
            x1 = x1 + x2 * h + 0.5 * a * h * h
            x2 = x2 + a * h
    return Run(
        t=np.asarray(out_t),
        y=np.asarray(out_y),
        yd=np.asarray(out_yd),
        u=np.asarray(out_u),
        adaptive_norm=np.asarray(out_w),
        diverged=diverged,
    )


def zero_start(law: ModuleType) -> Callable[[object, SubsystemInputs], object]:
    """The thesis's start for the sliding-mode laws: s(0) = 0, ∫e(0) = 0 (III.44), π̂ = 0."""

    def start(gains: object, inputs: SubsystemInputs) -> object:
        zeros = np.zeros(inputs.shape)
        if law.__name__.endswith("afcn_csosmc"):
            pi_hat = np.zeros((*inputs.shape, gains.regressor_size))
            return law.State(zeros, zeros, pi_hat, np.broadcast_to(gains.k2_initial, inputs.shape).copy())
        return law.State(zeros, zeros)

    return start


STEP_INERTIA = Case(step_reference, step_disturbance, 1.3, 20.0)  # iii-step: ΔI = 0.3 I with the disturbance
SINE_INERTIA = Case(sine_reference, sine_disturbance, 1.3, 0.0)


def random_inputs(rng: np.random.Generator, shape: tuple[int, ...], scale: float) -> SubsystemInputs:
    """Finite inputs of any size up to ``scale`` (G positive, as the nominal model's is)."""

    def draw() -> np.ndarray:
        return scale * rng.uniform(-1.0, 1.0, shape) * 10.0 ** rng.uniform(-3.0, 0.0, shape)

    g = 10.0 ** rng.uniform(-1.0, 2.0, shape)
    return SubsystemInputs(draw(), draw(), draw(), draw(), draw(), draw(), g)


def stack_gains(*gains: object) -> object:
    """One Gains whose per-subsystem arrays are (B, 6): gains[b] flies case b of a batch."""
    first = gains[0]
    stacked = {}
    for f in fields(first):
        value = getattr(first, f.name)
        if isinstance(value, np.ndarray) and value.shape == (6,):
            stacked[f.name] = np.stack([getattr(g, f.name) for g in gains])
    return replace(first, **stacked)
