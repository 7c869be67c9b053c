"""A model of PX4's state estimate (EKF2) as the autopilot reports it: truth plus its errors.

PX4 sends the offboard program its estimator's output, never the simulator's truth. Measured on
PX4 SITL (``../shared/px4-sitl/README.md``, ``docs/px4.md``): at rest the estimated height reads
−0.2 … +0.6 m and wanders 0.1–1.6 m for tens of seconds on the ground; in flight the position
swings ±0.3 m (x) and ±0.9 m (y) over 15–20 s, the heading is off by 3.5–13°; and the estimate
comes once per estimator cycle, which PX4 runs on whole IMU samples: EKF2_PREDICT_US = 10 ms on
SIH's 4 ms IMU gives 8 ms, so a 250 Hz ODOMETRY request gets ~125 Hz.

The model (no claim to be an EKF; what a controller downstream sees):

- a slowly drifting error on x, y, z and heading: first-order Gauss–Markov processes
  (time constant, stationary σ), drawn from their stationary law at start;
- white noise on position, velocity, attitude and body rates;
- a delay (whole estimator cycles) of the truth the estimate is of;
- one output per :attr:`EstimatorParams.output_period_s`.

Pure and vectorised over a leading batch axis (B vehicles, e.g. a Monte Carlo campaign): truth
rows in, estimate rows out; the randomness comes from the ``numpy.random.Generator`` passed in,
so a seed gives the same run. Rows are ``[x y z, vx vy vz, qw qx qy qz, p q r]`` in the project's
frames (NWU world, FLU body), as :class:`plant.simulator.PlantState`.

Example::

    params = EstimatorParams()
    rng = np.random.default_rng(7)
    state = estimator_start(params, batch=1, rng=rng)
    state, estimate = estimator_step(params, state, truth_rows, rng)   # once per output period
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from plant import frames
from plant.catalogue import ESTIMATORS

__all__ = ["ESTIMATORS", "EstimatorParams", "EstimatorState", "ROW_WIDTH", "estimator_start", "estimator_step",
           "true_attitude"]

ROW_WIDTH = 13


@dataclass(frozen=True)
class EstimatorParams:
    """The estimate's timing and error sizes (defaults: PX4 SITL with SIH, as measured)."""

    imu_period_s: float = 0.004            # SIH's IMU at 250 Hz
    predict_period_s: float = 0.010        # EKF2_PREDICT_US
    delay_cycles: int = 1                  # the estimate is of the truth this many cycles ago
    position_noise_m: float = 0.005
    velocity_noise_mps: float = 0.02
    attitude_noise_rad: float = math.radians(0.2)
    rate_noise_radps: float = 0.003
    xy_drift_sigma_m: tuple[float, float] = (0.3, 0.6)
    z_drift_sigma_m: float = 0.4
    yaw_drift_sigma_rad: float = math.radians(6.0)
    drift_time_s: tuple[float, float, float, float] = (15.0, 15.0, 30.0, 30.0)  # x, y, z, heading

    def __post_init__(self) -> None:
        if not (self.imu_period_s > 0.0 and self.predict_period_s > 0.0 and self.delay_cycles >= 0):
            raise ValueError(f"estimator timing must be positive: {self}")

    @property
    def output_period_s(self) -> float:
        """One estimator cycle: whole IMU samples, the first count reaching the predict period
        within half a sample (PX4's IMU down-sampler): 10 ms on 4 ms → 8 ms; 4 ms → 4 ms."""
        samples = max(1, math.ceil((self.predict_period_s - 0.5 * self.imu_period_s) / self.imu_period_s - 1e-9))
        return samples * self.imu_period_s

    @property
    def drift_sigma(self) -> np.ndarray:
        return np.array([*self.xy_drift_sigma_m, self.z_drift_sigma_m, self.yaw_drift_sigma_rad])


@dataclass(frozen=True)
class EstimatorState:
    """Per vehicle (leading axis B): the drifting errors [x y z m, heading rad] and the delay line."""

    drift: np.ndarray      # (B, 4)
    history: np.ndarray    # (B, delay_cycles + 1, 13): the oldest truth first
    filled: int            # how many history rows hold a truth yet


def estimator_start(params: EstimatorParams, batch: int, rng: np.random.Generator) -> EstimatorState:
    """B fresh estimators, their drift drawn from its stationary distribution."""
    drift = rng.standard_normal((batch, 4)) * params.drift_sigma
    return EstimatorState(drift, np.zeros((batch, params.delay_cycles + 1, ROW_WIDTH)), 0)


def _yaw_quaternions(angles: np.ndarray) -> np.ndarray:
    half = 0.5 * angles
    return np.stack([np.cos(half), np.zeros_like(half), np.zeros_like(half), np.sin(half)], axis=-1)


def estimator_step(params: EstimatorParams, state: EstimatorState, truth: np.ndarray,
                   rng: np.random.Generator) -> tuple[EstimatorState, np.ndarray]:
    """One estimator cycle: the truth rows (B, 13) now → (new state, estimate rows (B, 13))."""
    truth = np.asarray(truth, dtype=float)
    batch = truth.shape[0]
    period = params.output_period_s
    decay = np.exp(-period / np.asarray(params.drift_time_s))
    drift = state.drift * decay + rng.standard_normal((batch, 4)) * params.drift_sigma * np.sqrt(1.0 - decay ** 2)
    history = np.concatenate([state.history[:, 1:], truth[:, None, :]], axis=1)
    filled = min(state.filled + 1, history.shape[1])
    delayed = history[:, -filled]   # until the line is full, the oldest truth there is
    estimate = delayed.copy()
    estimate[:, 0:3] += drift[:, 0:3] + rng.standard_normal((batch, 3)) * params.position_noise_m
    estimate[:, 3:6] += rng.standard_normal((batch, 3)) * params.velocity_noise_mps
    # attitude: the heading drift about the world's z, then a small random tilt in the body
    tilt = rng.standard_normal((batch, 3)) * params.attitude_noise_rad
    body_error = frames.quat_normalize(np.concatenate([np.ones((batch, 1)), 0.5 * tilt], axis=1))
    q = frames.quat_multiply(_yaw_quaternions(drift[:, 3]), frames.quat_multiply(delayed[:, 6:10], body_error))
    estimate[:, 6:10] = frames.quat_normalize(q)
    estimate[:, 10:13] += rng.standard_normal((batch, 3)) * params.rate_noise_radps
    return EstimatorState(drift, history, filled), estimate


def true_attitude(state: EstimatorState, q_estimated: np.ndarray) -> np.ndarray:
    """The true attitudes (B, 4) whose estimates are ``q_estimated`` (B, 4), up to the noise.

    An autopilot's attitude loop tracks its setpoint on the *estimated* attitude: the vehicle
    ends where the estimate reads the setpoint, i.e. turned by the heading error. A plant whose
    inner loop runs on the truth gives it this attitude to reproduce that.
    """
    return frames.quat_normalize(frames.quat_multiply(_yaw_quaternions(-state.drift[:, 3]), q_estimated))
