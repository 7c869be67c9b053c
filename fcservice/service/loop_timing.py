"""Control-loop timing: period jitter, compute time and late ticks, as an explicit value.

`LoopTiming` is immutable; `record_tick` returns the next one. Periods are measured on the
clock the loop ticks on: simulation time (ODOMETRY timestamps) against a lockstep plant, where
the wall clock says nothing about the control, and wall time otherwise; both are kept.
A tick is late when its period exceeds 1.5 nominal periods (a state was missed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

LATE_FACTOR = 1.5


@dataclass(frozen=True)
class LoopTiming:
    """Running statistics of the loop (Welford sums, so O(1) memory)."""

    nominal_period: float
    ticks: int = 0
    late_ticks: int = 0
    last_state_time: float | None = None
    last_wall_time: float | None = None
    period_sum: float = 0.0
    period_sq_sum: float = 0.0
    period_count: int = 0
    wall_period_sum: float = 0.0
    wall_period_count: int = 0
    compute_sum: float = 0.0
    compute_max: float = 0.0
    jitter_max: float = 0.0

    @property
    def period_mean(self) -> float:
        return self.period_sum / self.period_count if self.period_count else math.nan

    @property
    def jitter_rms(self) -> float:
        """RMS deviation of the period from the nominal one [s]."""
        if not self.period_count:
            return math.nan
        n = self.period_count
        mean_sq = self.period_sq_sum / n - 2 * self.nominal_period * self.period_sum / n
        return math.sqrt(max(mean_sq + self.nominal_period**2, 0.0))

    @property
    def compute_mean(self) -> float:
        return self.compute_sum / self.ticks if self.ticks else math.nan

    @property
    def wall_rate_hz(self) -> float:
        """Ticks per wall-clock second (how fast a lockstep pair runs)."""
        return self.wall_period_count / self.wall_period_sum if self.wall_period_sum > 0 else math.nan

    def summary(self) -> dict[str, float | int]:
        """Plain numbers for telemetry and the run folder (times in ms)."""
        return {
            "ticks": self.ticks,
            "late_ticks": self.late_ticks,
            "period_mean_ms": 1e3 * self.period_mean,
            "jitter_rms_ms": 1e3 * self.jitter_rms,
            "jitter_max_ms": 1e3 * self.jitter_max,
            "compute_mean_ms": 1e3 * self.compute_mean,
            "compute_max_ms": 1e3 * self.compute_max,
            "wall_rate_hz": self.wall_rate_hz,
        }


def record_tick(timing: LoopTiming, state_time: float, wall_time: float, compute_time: float) -> LoopTiming:
    """The timing after one tick at `state_time` (the loop's clock) and `wall_time` [s]."""
    period_sum, period_sq_sum, period_count = timing.period_sum, timing.period_sq_sum, timing.period_count
    late, jitter_max = timing.late_ticks, timing.jitter_max
    if timing.last_state_time is not None:
        period = state_time - timing.last_state_time
        period_sum += period
        period_sq_sum += period * period
        period_count += 1
        jitter_max = max(jitter_max, abs(period - timing.nominal_period))
        late += period > LATE_FACTOR * timing.nominal_period
    wall_sum, wall_count = timing.wall_period_sum, timing.wall_period_count
    if timing.last_wall_time is not None:
        wall_sum += wall_time - timing.last_wall_time
        wall_count += 1
    return LoopTiming(
        nominal_period=timing.nominal_period,
        ticks=timing.ticks + 1,
        late_ticks=late,
        last_state_time=state_time,
        last_wall_time=wall_time,
        period_sum=period_sum,
        period_sq_sum=period_sq_sum,
        period_count=period_count,
        wall_period_sum=wall_sum,
        wall_period_count=wall_count,
        compute_sum=timing.compute_sum + compute_time,
        compute_max=max(timing.compute_max, compute_time),
        jitter_max=jitter_max,
    )


def achieved_state_rate(timing: LoopTiming, after_s: float) -> float | None:
    """The rate [Hz] states came at, once `after_s` of vehicle time has been timed (else None)."""
    if timing.period_count * timing.nominal_period < after_s:
        return None
    return 1.0 / timing.period_mean
