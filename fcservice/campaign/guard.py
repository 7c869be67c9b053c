"""The numeric guards of `fcservice.control.divergence` over a batch of runs, one tick at a time.

`divergence.check` watches one vehicle in the service's loop; a chunk of thousands of runs
cannot afford one Python call per run and tick, so this applies the same criteria, in the same
order and with the same `GuardLimits` and `bounds_for`, to the whole batch at once (a test
holds its verdicts equal to `check`'s, run by run). Each run gets the first verdict it earns;
`KINDS` are `divergence.Verdict.kind`s.
"""

from __future__ import annotations

import numpy as np

from fcservice.control.divergence import GuardLimits, bounds_for
from fcservice.control.types import Command
from fcservice.control.vehicle import NominalVehicle

__all__ = ["KINDS", "BatchGuard"]

KINDS = ("non-finite", "adaptive", "command", "tilt", "rate", "position")


def _held(since: np.ndarray, active: np.ndarray, t: float) -> np.ndarray:
    return np.where(active, np.where(np.isnan(since), t, since), np.nan)


class BatchGuard:
    """`divergence.check` for R runs: `update` returns each run's verdict index into `KINDS`
    (−1: none) for this tick."""

    def __init__(self, runs: int, vehicle: NominalVehicle, gains: object,
                 limits: GuardLimits = GuardLimits()) -> None:
        self.limits = limits
        bounds = bounds_for(vehicle, gains)
        self._authority = bounds.authority
        self._norm_limit = np.minimum(bounds.adaptive * (1.0 + limits.adaptive_margin),
                                      limits.adaptive_norm_max)
        self._since = np.full((4, runs), np.nan)   # command, tilt, rate, position

    def update(self, t: float, position: np.ndarray, velocity: np.ndarray, quaternion: np.ndarray,
               body_rates: np.ndarray, command: Command, reference_position: np.ndarray) -> np.ndarray:
        runs = position.shape[0]
        d = command.diagnostics
        parts = [command.u, command.thrust, command.torque, command.attitude, command.body_rates,
                 command.attitude_reference, d.adaptive_norm, position, velocity, quaternion, body_rates]
        finite = np.ones(runs, dtype=bool)
        for part in parts:
            if part is not None:
                finite &= np.isfinite(np.reshape(part, (runs, -1))).all(axis=1)
        adaptive = (np.asarray(d.adaptive_norm, dtype=float) > self._norm_limit).any(axis=1)
        u_ratio = (np.abs(np.asarray(command.u, dtype=float)) / self._authority).max(axis=1)
        x, y = quaternion[:, 1], quaternion[:, 2]
        tilt = np.arccos(np.clip(1.0 - 2.0 * (x * x + y * y), -1.0, 1.0))
        rates = np.abs(body_rates).max(axis=1)
        error = np.sqrt(((position - reference_position) ** 2).sum(axis=1))
        limits = self.limits
        conditions = (u_ratio > limits.command_factor, tilt > limits.tilt,
                      rates > limits.body_rate, error > limits.position_error)
        # `check` returns before updating its windows on a non-finite or adaptive verdict
        windowed = finite & ~adaptive
        for i, active in enumerate(conditions):
            self._since[i] = np.where(windowed, _held(self._since[i], active, t), self._since[i])
        windows = (limits.window, limits.window, limits.window, limits.position_window)
        lasted = [~np.isnan(since) & (t - since >= window - 1e-9)
                  for since, window in zip(self._since, windows)]
        verdict = np.full(runs, -1)
        for kind in range(len(KINDS) - 1, -1, -1):   # the first kind that holds wins
            holds = (~finite if kind == 0 else (finite & adaptive) if kind == 1
                     else windowed & lasted[kind - 2])
            verdict = np.where(holds, kind, verdict)
        return verdict
