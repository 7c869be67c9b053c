"""A chunk of runs flown together: one law, one scenario, R vehicles, one batched control loop.

The loop is `fcservice.evaluation.sim.simulate`'s with a leading batch axis: each control period
the R states go through the sensors (`plant.batch_sensors`) into one `FlightController` (the
library takes the batch axis), its commands become setpoints as the service normalises them
(`fcservice.setpoint.commands_to_setpoints`, the vectorised `command_to_setpoint`) and
`plant.batch.BatchPlant` flies them for one period.
A run is recorded as diverged and frozen, while the chunk goes on, when its tracking error stays
outside the envelope of `fcservice.evaluation.metrics` for its hold time (the rule of
`fcservice sim` and `fcservice eval`), when a numeric guard of `fcservice.control.divergence`
trips on what the service sees (`guard.BatchGuard`: a flipped vehicle resting on the ground
passes the envelope, not the tilt guard), or when its plant went non-finite. Its metrics are
those of its samples up to that tick; `divergence` says why (`DIVERGENCE_KINDS`).

Metrics are accumulated per run as the flight goes (the keys and definitions of
`compute_metrics`, so a chunk of thousands of 60 s runs never holds their trajectories);
with ``record=True`` the trajectories are kept too, as one `FlightLog` per run.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from fcservice.campaign.guard import KINDS, BatchGuard
from fcservice.control.cascade import FlightController
from fcservice.control.laws import law_id
from fcservice.control.types import VehicleState
from fcservice.control.vehicle import NominalVehicle
from fcservice.evaluation.metrics import AXES, DIVERGED_HOLD_TIME, outside_envelope, wrapped_errors
from fcservice.flightlog import FlightLog
from fcservice.guidance import reference_series
from fcservice.setpoint import THRUST_LIMITS, commands_to_setpoints
from plant.batch import ATTITUDE_MODE, COMMAND_WIDTH, TORQUE_MODE, BatchPlant, RunWorld
from plant.batch_sensors import BatchSensors, SensorSpec
from plant.frames import quat_to_euler
from plant.scenario import Scenario

__all__ = ["ChunkResult", "DIVERGENCE_KINDS", "RunSpec", "METRIC_KEYS", "fly_chunk"]

#: Why a run diverged: "" (it did not), the envelope rule, a guard `KINDS`, or its plant.
DIVERGENCE_KINDS = ("", "envelope", *KINDS, "plant")

_DELAY_BLOCK = 250   # control periods of latency jitter drawn at once per run

METRIC_KEYS = ("rmse_position", "rmse_rotation", "maxae_position", "maxae_rotation",
               "rmse_position_euclidean", "saturation_pct", "diverged", "flight_time", "samples",
               *(f"{name}_{axis}" for name in ("rmse", "maxae", "effort_rms", "chattering")
                 for axis in AXES))


@dataclass(frozen=True)
class RunSpec:
    """One run of a chunk: its world, its sensors, its control-loop latency [s] (plus a jitter
    drawn uniformly in [0, jitter] each period) and the seed of its random streams."""

    world: RunWorld
    sensors: SensorSpec = SensorSpec()
    latency: float = 0.0
    jitter: float = 0.0
    seed: int = 0


@dataclass
class ChunkResult:
    """Per run (arrays over the chunk): the metrics of `METRIC_KEYS`, why and when [s] it
    diverged (`DIVERGENCE_KINDS`, NaN: it did not), and with ``record`` the flights; and the
    wall and process CPU time [s] and control steps of the loop itself (the chunk's set-up
    left out; the CPU time is the figure less sensitive to a shared machine's load)."""

    metrics: dict[str, np.ndarray]
    divergence: np.ndarray
    diverged_at: np.ndarray
    loop_wall_s: float = math.nan
    loop_steps: int = 0
    loop_cpu_s: float = math.nan
    logs: list[FlightLog] = field(default_factory=list)


def _generators(seed: int) -> list[np.random.Generator]:
    """A run's independent streams (sensors, gusts, latency), from its seed alone."""
    return [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(3)]


class _Metrics:
    """Running sums of `compute_metrics`'s quantities over each run's samples so far."""

    def __init__(self, runs: int) -> None:
        self.square = np.zeros((runs, 6))
        self.count = np.zeros((runs, 6))
        self.maxae = np.full((runs, 6), -np.inf)
        self.effort = np.zeros((runs, 6))
        self.effort_count = np.zeros((runs, 6))
        self.variation = np.zeros((runs, 6))
        self.variation_count = np.zeros((runs, 6))
        self.euclidean = np.zeros(runs)
        self.euclidean_count = np.zeros(runs)
        self.clipped = np.zeros(runs)
        self.samples = np.zeros(runs, dtype=np.int64)
        self.last_u = np.full((runs, 6), np.nan)

    def add(self, alive: np.ndarray, errors: np.ndarray, u: np.ndarray) -> None:
        a = alive[:, None]
        finite = np.isfinite(errors) & a
        e = np.where(finite, errors, 0.0)
        self.square += e * e
        self.count += finite
        self.maxae = np.where(finite, np.maximum(self.maxae, np.abs(e)), self.maxae)
        rows = finite[:, :3].all(axis=1)
        self.euclidean += np.where(rows, (e[:, :3] ** 2).sum(axis=1), 0.0)
        self.euclidean_count += rows
        fu = np.isfinite(u) & a
        v = np.where(fu, u, 0.0)
        self.effort += v * v
        self.effort_count += fu
        step = u - self.last_u
        fd = np.isfinite(step) & a
        self.variation += np.where(fd, np.abs(step), 0.0)
        self.variation_count += fd
        self.last_u = np.where(a, u, self.last_u)
        self.samples += alive

    def finish(self, rate_hz: float, diverged: np.ndarray) -> dict[str, np.ndarray]:
        def per_axis(total: np.ndarray, count: np.ndarray) -> np.ndarray:
            with np.errstate(invalid="ignore", divide="ignore"):
                return np.where(count > 0, np.sqrt(total / np.maximum(count, 1)), np.nan)

        def summed(values: np.ndarray) -> np.ndarray:
            finite = np.isfinite(values)
            return np.where(finite.any(axis=1), np.where(finite, values, 0.0).sum(axis=1), np.nan)

        rmse = per_axis(self.square, self.count)
        maxae = np.where(self.count > 0, self.maxae, np.nan)
        effort = per_axis(self.effort, self.effort_count)
        duration = (self.samples - 1) / rate_hz
        with np.errstate(invalid="ignore", divide="ignore"):
            chattering = np.where((self.variation_count > 0) & (duration[:, None] > 0),
                                  self.variation / duration[:, None], np.nan)
            euclidean = np.where(self.euclidean_count > 0,
                                 np.sqrt(self.euclidean / np.maximum(self.euclidean_count, 1)), np.nan)
        out = {
            "rmse_position": summed(rmse[:, :3]), "rmse_rotation": summed(rmse[:, 3:]),
            "maxae_position": summed(maxae[:, :3]), "maxae_rotation": summed(maxae[:, 3:]),
            "rmse_position_euclidean": euclidean,
            "saturation_pct": 100.0 * self.clipped / np.maximum(self.samples, 1),
            "diverged": diverged.astype(float), "flight_time": np.maximum(duration, 0.0),
            "samples": self.samples.astype(float),
        }
        for name, values in (("rmse", rmse), ("maxae", maxae), ("effort_rms", effort),
                             ("chattering", chattering)):
            for i, axis in enumerate(AXES):
                out[f"{name}_{axis}"] = values[:, i]
        return out


def fly_chunk(scenario: Scenario, law: str, runs: list[RunSpec], output: str = "torque",
              preset: str = "tuned", rate_hz: float = 250.0, physics_dt: float = 1e-3,
              duration: float | None = None, record: bool = False) -> ChunkResult:
    """Fly `runs` of `scenario` with `law` together; per run metrics (and flights)."""
    count = len(runs)
    streams = [_generators(spec.seed) for spec in runs]
    plant = BatchPlant([spec.world for spec in runs], control_period=1.0 / rate_hz, dt=physics_dt,
                       generators=[s[1] for s in streams])
    sensors = BatchSensors([spec.sensors for spec in runs], [s[0] for s in streams])
    latency = np.array([spec.latency for spec in runs])
    jitter = np.array([spec.jitter for spec in runs])
    delayed = bool((latency > 0).any() or (jitter > 0).any())
    # the laws know the nominal (thesis) vehicle; each run flies its own sampled one
    controller = FlightController(law=law, output=output, preset=preset, rate_hz=rate_hz, vehicle=NominalVehicle())
    vehicle = controller.config.vehicle
    mode = TORQUE_MODE if output == "torque" else ATTITUDE_MODE

    n = int(round((duration if duration is not None else scenario.duration) * rate_hz))
    t = np.arange(n) / rate_hz
    metrics = _Metrics(count)
    diverged = np.zeros(count, dtype=bool)
    why = np.zeros(count, dtype=np.int64)             # index into DIVERGENCE_KINDS
    diverged_at = np.full(count, np.nan)
    guard = BatchGuard(count, vehicle, controller.gains)
    outside_since = np.full(count, np.nan)
    setpoints = np.zeros((count, COMMAND_WIDTH))
    delays = np.zeros((count, 0), dtype=np.int64)
    trace = {key: np.full((n, count, 6), np.nan) for key in ("y", "y_ref", "u")} if record else {}
    clipped_trace = np.zeros((n, count), dtype=bool)
    started, started_cpu, steps = time.perf_counter(), time.process_time(), 0
    for k, reference in enumerate(reference_series(scenario, t)):
        steps = k + 1
        alive = plant.active.copy()
        x = plant.x
        y = np.concatenate([x[:, 0:3], quat_to_euler(x[:, 6:10])], axis=1)
        seen = sensors.report(x[:, :13])
        command = controller.update(float(t[k]), VehicleState(seen[:, 0:3], seen[:, 3:6],
                                                              seen[:, 6:10], seen[:, 10:13]), reference)
        y_ref = np.concatenate([np.broadcast_to(reference.position, (count, 3)),
                                command.attitude_reference], axis=1)
        u = np.array(command.u, dtype=float)
        if command.torque is None:
            u[:, 3:] = np.nan   # the autopilot's attitude loop made the torques, not the law
        errors = wrapped_errors(y_ref, y)
        metrics.add(alive, errors, u)
        if record:
            trace["y"][k], trace["y_ref"][k], trace["u"][k] = y, y_ref, u
        # the envelope rule of `fcservice sim`: outside for the hold time → diverged at this sample
        outside = outside_envelope(errors)
        outside_since = np.where(outside, np.where(np.isnan(outside_since), t[k], outside_since), np.nan)
        envelope = outside & (t[k] - outside_since >= DIVERGED_HOLD_TIME)
        verdict = guard.update(float(t[k]), seen[:, 0:3], seen[:, 3:6], seen[:, 6:10], seen[:, 10:13],
                               command, y_ref[:, :3])
        lost = alive & (envelope | (verdict >= 0))
        if lost.any():
            why = np.where(lost, np.where(envelope, 1, verdict + 2), why)
            diverged_at = np.where(lost, t[k], diverged_at)
            diverged |= lost
            plant.freeze(lost)
        setpoint = commands_to_setpoints(command, vehicle, THRUST_LIMITS)
        setpoints[:, 10] = setpoint.thrust
        if setpoint.torque is not None:   # the autopilot scales the normalised torque by its vehicle's
            np.multiply(setpoint.torque, plant.torque_max, out=setpoints[:, 0:3])
        else:
            setpoints[:, 3:7] = setpoint.attitude
            setpoints[:, 7:10] = setpoint.body_rates
        if delayed:
            if delays.shape[1] == 0:
                delays = np.stack([np.round((latency[r] + jitter[r] * streams[r][2].random(_DELAY_BLOCK))
                                            / physics_dt).astype(np.int64) for r in range(count)])
            plant_delay, delays = delays[:, 0], delays[:, 1:]
        else:
            plant_delay = None
        plant.step(mode, setpoints, plant_delay)
        clipped = setpoint.clipped
        metrics.clipped += clipped & alive
        clipped_trace[k] = clipped
        newly_failed = plant.failed & alive & ~diverged
        if newly_failed.any():
            why = np.where(newly_failed, len(DIVERGENCE_KINDS) - 1, why)
            diverged_at = np.where(newly_failed, t[k], diverged_at)
            diverged |= newly_failed
        if not plant.active.any():
            break
    loop_wall_s, loop_cpu_s = time.perf_counter() - started, time.process_time() - started_cpu
    result = ChunkResult(metrics.finish(rate_hz, diverged), np.array(DIVERGENCE_KINDS, dtype=object)[why],
                         diverged_at, loop_wall_s, steps, loop_cpu_s)
    if record:
        for r in range(count):
            samples = int(metrics.samples[r])
            result.logs.append(FlightLog(
                t=t[:samples], y=trace["y"][:samples, r], y_ref=trace["y_ref"][:samples, r],
                u=trace["u"][:samples, r], law=np.full(samples, law_id(law)),
                clipped=clipped_trace[:samples, r], compute_time=np.full(samples, math.nan),
                meta={"scenario": scenario.name, "laws": [law], "output": output,
                      "preset": preset, "rate_hz": float(rate_hz), "diverged": bool(diverged[r]),
                      "model": "newton-euler", "physics_dt": physics_dt, "seed": runs[r].seed}))
    return result
