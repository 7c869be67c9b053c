"""Dryden turbulence for a batch of runs: a seeded shaping filter per run (MIL-F-8785C).

Gust intensity and scale lengths at low altitude (h < 1000 ft, MIL-F-8785C §3.7.2.3, as
MIL-HDBK-1797 repeats them), with h in feet and W20 the mean wind speed at 20 ft:

    L_w = h,   L_u = L_v = h / (0.177 + 0.000823 h)^1.2
    σ_w = 0.1 W20,   σ_u = σ_v = σ_w / (0.177 + 0.000823 h)^0.4

Each gust component is the first-order Dryden form H(s) = σ √(2L/πV) / (1 + (L/V) s) driven by
white noise, discretised exactly at the physics step: g ← a g + σ √(1 − a²) η with
a = exp(−V dt / L), so its stationary standard deviation is σ whatever dt. This is the exact
longitudinal spectrum and the first-order approximation of the lateral and vertical ones (the
discrete Dryden block of common simulation tools makes the same choice). V is the airspeed the
frozen-turbulence hypothesis needs; a hovering vehicle has none of its own, so the mean wind
speed is used, no less than `MIN_AIRSPEED`. The standard's formulas hold from 10 ft up: a
lower altitude is taken as 10 ft.

The gusts are velocities [m/s] (u along the mean wind, v across it, w up); `gust_force` turns
them into the world-frame force a linear drag coefficient makes of them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

__all__ = ["DrydenGusts", "DrydenSpec", "MIN_AIRSPEED", "dryden_intensity", "gust_force"]

FEET = 0.3048
MIN_AIRSPEED = 1.0        # [m/s]: the frozen-turbulence airspeed of a hover in calm air
_LOWEST_FEET = 10.0       # the low-altitude model's lower bound


@dataclass(frozen=True)
class DrydenSpec:
    """One run's turbulence: mean wind W20 [m/s] from `direction` [rad] (the way it blows,
    NWU heading), at `altitude` [m]; `drag` [N s/m] turns gust velocity into force."""

    w20: float
    direction: float = 0.0
    altitude: float = 2.0
    drag: float = 0.3


def dryden_intensity(altitude_m: float, w20: float) -> tuple[np.ndarray, np.ndarray]:
    """(σ_u, σ_v, σ_w) [m/s] and (L_u, L_v, L_w) [m] at `altitude_m` for mean wind `w20` [m/s]."""
    h = max(altitude_m / FEET, _LOWEST_FEET)
    shape = 0.177 + 0.000823 * h
    length_uv = h / shape**1.2
    sigma_w = 0.1 * w20
    sigma_uv = sigma_w / shape**0.4
    return (np.array([sigma_uv, sigma_uv, sigma_w]),
            np.array([length_uv, length_uv, h]) * FEET)


@njit(cache=True)
def _filter(state: np.ndarray, a: np.ndarray, b: np.ndarray, noise: np.ndarray,
            out: np.ndarray) -> None:
    """g ← a g + b η per run and component over the steps of `noise` (R, n, 3) into `out`."""
    for r in range(noise.shape[0]):
        for k in range(noise.shape[1]):
            for i in range(3):
                state[r, i] = a[r, i] * state[r, i] + b[r, i] * noise[r, k, i]
                out[r, k, i] = state[r, i]


class DrydenGusts:
    """The gust velocities of a batch of runs, a block of physics steps at a time.

    Each run draws from its own generator, so a run's gusts do not depend on which other runs
    share its batch. A run with W20 = 0 has no gusts. The filter starts in its stationary
    distribution (no spin-up transient).
    """

    def __init__(self, specs: list[DrydenSpec | None], generators: list[np.random.Generator],
                 dt: float) -> None:
        runs = len(specs)
        sigma = np.zeros((runs, 3))
        length = np.ones((runs, 3))
        speed = np.full(runs, MIN_AIRSPEED)
        direction = np.zeros(runs)
        self.w20 = np.zeros(runs)
        self.drag = np.zeros(runs)
        for r, spec in enumerate(specs):
            if spec is None:
                continue
            sigma[r], length[r] = dryden_intensity(spec.altitude, spec.w20)
            speed[r] = max(spec.w20, MIN_AIRSPEED)
            direction[r] = spec.direction
            self.w20[r] = spec.w20
            self.drag[r] = spec.drag
        self.a = np.exp(-speed[:, None] * dt / length)
        self.b = sigma * np.sqrt(1.0 - self.a * self.a)
        self._cos, self._sin = np.cos(direction), np.sin(direction)
        self._generators = generators
        self._active = np.array([spec is not None and spec.w20 > 0.0 for spec in specs])
        self.state = np.zeros((runs, 3))
        for r in np.flatnonzero(self._active):
            self.state[r] = sigma[r] * generators[r].standard_normal(3)

    @property
    def any(self) -> bool:
        return bool(self._active.any())

    def block(self, steps: int) -> np.ndarray:
        """Wind velocities (R, steps, 3) in the world frame (NWU) for the next `steps` steps:
        the mean wind W20 along its direction plus the gusts."""
        noise = np.zeros((len(self._active), steps, 3))
        for r in np.flatnonzero(self._active):
            noise[r] = self._generators[r].standard_normal((steps, 3))
        along = np.empty_like(noise)
        _filter(self.state, self.a, self.b, noise, along)
        c, s = self._cos[:, None], self._sin[:, None]
        world = np.empty_like(along)
        along[..., 0] += self.w20[:, None]
        world[..., 0] = c * along[..., 0] - s * along[..., 1]
        world[..., 1] = s * along[..., 0] + c * along[..., 1]
        world[..., 2] = along[..., 2]
        return world


def gust_force(velocity: np.ndarray, drag: np.ndarray) -> np.ndarray:
    """World-frame force [N] of air moving at `velocity` (..., 3) on a body of linear drag
    `drag` [N s/m] (leading axes of `velocity` beyond the runs broadcast)."""
    return velocity * drag.reshape(drag.shape + (1,) * (velocity.ndim - drag.ndim))
