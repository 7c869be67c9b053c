"""What a batch of vehicles reports: the true state delayed, biased and noisy, per run.

A simple model (no estimator): each control period the reported state is the true state of
`delay` periods before, plus white noise on position, velocity, attitude (a small rotation
about a random axis) and body rates, plus a constant gyro bias drawn once per run. A run with
no noise, bias and delay reports its true state bit for bit. Each run draws from its own
generator, so what it sees does not depend on the other runs of its batch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from plant.frames import quat_multiply, quat_normalize

__all__ = ["SensorSpec", "BatchSensors"]

_BLOCK = 250   # control periods of noise drawn at once per run


@dataclass(frozen=True)
class SensorSpec:
    """One run's sensors: standard deviations of the white noise on position [m], velocity
    [m/s], attitude [rad] and body rates [rad/s]; the gyro bias's standard deviation [rad/s]
    (drawn once); the delay in control periods."""

    position_noise: float = 0.0
    velocity_noise: float = 0.0
    attitude_noise: float = 0.0
    rate_noise: float = 0.0
    rate_bias: float = 0.0
    delay: int = 0


class BatchSensors:
    """The reported states of R runs; `report` once per control period, in order."""

    def __init__(self, specs: list[SensorSpec], generators: list[np.random.Generator]) -> None:
        self._generators = generators
        self._sigma = np.array([[s.position_noise, s.velocity_noise, s.attitude_noise, s.rate_noise]
                                for s in specs], dtype=float).reshape(len(specs), 4)
        self._noisy = np.flatnonzero((self._sigma > 0.0).any(axis=1))
        self.bias = np.array([s.rate_bias * g.standard_normal(3) if s.rate_bias > 0.0 else np.zeros(3)
                              for s, g in zip(specs, generators)]).reshape(len(specs), 3)
        self._delay = np.array([s.delay for s in specs], dtype=int)
        self._depth = int(self._delay.max()) + 1 if len(self._delay) else 1
        self._history: np.ndarray | None = None   # (depth, R, 13) true states, a ring
        self._newest = 0                          # the ring's slot of the newest state
        self._runs = np.arange(len(specs))
        self._noise = np.zeros((0, len(specs), 12))
        self._used = 0

    def _draw(self) -> None:
        runs = len(self._generators)
        noise = np.zeros((_BLOCK, runs, 12))
        for r in self._noisy:
            noise[:, r] = self._generators[r].standard_normal((_BLOCK, 12))
        self._noise, self._used = noise, 0

    def report(self, true_state: np.ndarray) -> np.ndarray:
        """The reported (position, velocity, quaternion, body rates) rows (R, 13) of `true_state`
        (R, 13, the Newton–Euler layout without rotor speeds)."""
        depth = self._depth
        if self._history is None:
            self._history = np.repeat(true_state[None], depth, axis=0)   # the past is the start
        else:
            self._newest = (self._newest + 1) % depth
            self._history[self._newest] = true_state
        seen = self._history[(self._newest - self._delay) % depth, self._runs]   # a copy
        if self._noisy.size:
            if self._used == len(self._noise):
                self._draw()
            eta = self._noise[self._used]
            self._used += 1
            sigma = self._sigma
            seen[:, 0:3] += sigma[:, 0:1] * eta[:, 0:3]
            seen[:, 3:6] += sigma[:, 1:2] * eta[:, 3:6]
            tilted = sigma[:, 2] > 0.0
            if tilted.any():
                half = 0.5 * sigma[tilted, 2:3] * eta[tilted, 6:9]
                small = np.concatenate([np.ones((len(half), 1)), half], axis=1)
                seen[tilted, 6:10] = quat_normalize(quat_multiply(seen[tilted, 6:10], small))
            seen[:, 10:13] += sigma[:, 3:4] * eta[:, 9:12]
        seen[:, 10:13] += self.bias
        return seen
