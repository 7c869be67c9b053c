"""`fcservice bench` sections in one process: the control step (one vehicle and batched), the
fractional operators, the physics step and the in-process simulation."""

from __future__ import annotations

import cProfile
import io
import pstats
import re
import time
from pathlib import Path
from typing import Any

import numpy as np

from fcservice.bench.common import (
    BATCH_SIZES,
    HEADLINE_LAW,
    MEMORIES,
    RATE_HZ,
    SCENARIO,
    SETTLING_STEPS,
    BenchSettings,
    median_p99,
    progress,
)
from fcservice.control import fractional
from fcservice.control.cascade import FlightController
from fcservice.control.laws import LAWS
from fcservice.control.types import Reference, VehicleState
from fcservice.control.vehicle import NominalVehicle
from fcservice.guidance import reference_series
from plant.params import VehicleParams
from plant.scenario import load_scenario
from plant.simulator import Simulator

# ---------------------------------------------------------------------- control step


def _flight_inputs(samples: int, batch: int | None = None) -> list[tuple[float, VehicleState, Reference]]:
    """`samples` control periods of iv-eight with the vehicle slightly off its reference.

    The laws then see realistic, non-zero errors without a plant in the loop; with `batch`,
    every run is offset differently so none of the arithmetic is trivially shared.
    """
    scenario = load_scenario(SCENARIO)
    t = np.arange(samples) / RATE_HZ
    offsets = np.zeros(3) if batch is None else np.linspace(-0.2, 0.2, batch)[:, None] * np.ones(3)
    level = np.array([1.0, 0.0, 0.0, 0.0])
    quaternion = level if batch is None else np.broadcast_to(level, (batch, 4))
    rates = np.zeros(3) if batch is None else np.zeros((batch, 3))
    inputs = []
    for k, reference in enumerate(reference_series(scenario, t)):
        position = reference.position + 0.05 + offsets
        velocity = reference.velocity + 0.0 * offsets
        inputs.append((float(t[k]), VehicleState(position, velocity, quaternion, rates), reference))
    return inputs


def control_step(settings: BenchSettings) -> dict[str, dict[str, float]]:
    """FlightController.update (torque output: all six laws) per law, one vehicle."""
    inputs = _flight_inputs(settings.control_samples)
    result = {}
    for law in LAWS:
        controller = FlightController(law=law, output="torque", rate_hz=RATE_HZ, vehicle=NominalVehicle())
        times, cpu_times = [], []
        for t, state, reference in inputs:
            started, cpu_started = time.perf_counter(), time.process_time()
            controller.update(t, state, reference)
            cpu_times.append(time.process_time() - cpu_started)
            times.append(time.perf_counter() - started)
        result[law] = median_p99(times[SETTLING_STEPS:], 1e6)
        # CPU time leaves out the time this process waited for a core (the machine is shared)
        result[law]["cpu_median"] = float(np.median(cpu_times[SETTLING_STEPS:])) * 1e6
        progress(f"control step {law}: median {result[law]['median']:.0f} µs")
    return result


def batch_step(settings: BenchSettings) -> dict[str, dict[str, float]]:
    """The same update over N independent runs: wall time per run and step [ns]."""
    result: dict[str, dict[str, float]] = {law: {} for law in LAWS}
    for n in BATCH_SIZES:
        inputs = _flight_inputs(settings.batch_repeats + SETTLING_STEPS, batch=n)
        for law in LAWS:
            controller = FlightController(law=law, output="torque", rate_hz=RATE_HZ, vehicle=NominalVehicle())
            for t, state, reference in inputs[:SETTLING_STEPS]:
                controller.update(t, state, reference)
            times = []
            for t, state, reference in inputs[SETTLING_STEPS:]:
                started = time.perf_counter()
                controller.update(t, state, reference)
                times.append(time.perf_counter() - started)
            result[law][str(n)] = float(np.median(times)) / n * 1e9
        progress(f"batch N={n}: {result[HEADLINE_LAW][str(n)]:.0f} ns per run-step ({HEADLINE_LAW})")
    return result


# ---------------------------------------------------------------------- fractional operators


def fractional_operators(settings: BenchSettings) -> dict[str, dict[str, float]]:
    """One sample of D^α over the three attitude subsystems, Oustaloup vs Grünwald–Letnikov.

    For GL, L is the memory (the history is pre-filled to L samples, as after L samples of
    flight); for Oustaloup, L is how many samples the filter has already run — its cost does
    not depend on it.
    """
    alpha = np.array([0.3, 0.3, 0.3])
    dt = 1.0 / RATE_HZ
    rng = np.random.default_rng(7)
    signal = rng.standard_normal((settings.fractional_samples, 3))
    result: dict[str, dict[str, float]] = {"oustaloup": {}, "grunwald_letnikov": {}}
    operator = fractional.oustaloup(alpha, dt)
    for memory in MEMORIES:
        state = fractional.initial_state(operator, np.zeros(3))
        for k in range(memory):
            state, _ = fractional.step(operator, state, signal[k % len(signal)])
        times = []
        for x in signal:
            started = time.perf_counter()
            state, _ = fractional.step(operator, state, x)
            times.append(time.perf_counter() - started)
        result["oustaloup"][str(memory)] = float(np.median(times)) * 1e6
        gl = fractional.GrunwaldLetnikov(alpha, dt, memory=memory)
        gl_state = fractional.GrunwaldLetnikovState(history=np.zeros((3, memory)), origin=np.zeros(3))
        times = []
        for x in signal:
            started = time.perf_counter()
            gl_state, _ = fractional.step(gl, gl_state, x)
            times.append(time.perf_counter() - started)
        result["grunwald_letnikov"][str(memory)] = float(np.median(times)) * 1e6
    progress(
        f"fractional: Oustaloup {result['oustaloup']['10000']:.1f} µs, "
        f"GL(L=10000) {result['grunwald_letnikov']['10000']:.1f} µs per sample"
    )
    return result


# ---------------------------------------------------------------------- physics


def physics_step(settings: BenchSettings) -> dict[str, float]:
    """One 1 ms physics step: the bare simulator (both models) and with the autopilot's loop."""
    from plant.autopilot.core import AutopilotCore
    from plant.autopilot.setpoints import TorqueSetpoint

    scenario = load_scenario(SCENARIO)
    result = {}
    for key, model in (("simulator_step", "newton-euler"), ("simulator_step_thesis", "thesis")):
        simulator = Simulator(VehicleParams(), scenario, model=model)
        simulator.armed = True
        simulator.start_scenario(0.0)
        hover = [simulator.params.hover_rotor_speed] * 4
        for _ in range(SETTLING_STEPS):  # the first call loads the kernels
            simulator.step(hover)
        started, cpu_started = time.perf_counter(), time.process_time()
        for _ in range(settings.physics_steps):
            simulator.step(hover)
        result[f"{key}_cpu"] = (time.process_time() - cpu_started) / settings.physics_steps * 1e6
        result[key] = (time.perf_counter() - started) / settings.physics_steps * 1e6
    simulator = Simulator(VehicleParams(), scenario)
    simulator.start_scenario(0.0)
    core = AutopilotCore(simulator, control_period=1.0 / RATE_HZ)
    core.set_armed(True)
    setpoint = TorqueSetpoint((0.0, 0.0, 0.0), core.hover_thrust_norm)
    periods = max(settings.physics_steps // 4, 1)
    for _ in range(SETTLING_STEPS):
        core.step(setpoint)
    started, cpu_started = time.perf_counter(), time.process_time()
    for _ in range(periods):
        core.step(setpoint)
    steps = round(periods / RATE_HZ / simulator.dt)
    result["autopilot_physics_step_cpu"] = (time.process_time() - cpu_started) / steps * 1e6
    result["autopilot_physics_step"] = (time.perf_counter() - started) / steps * 1e6
    progress(
        f"physics: {result['simulator_step']:.1f} µs per step, "
        f"{result['autopilot_physics_step']:.1f} µs with the autopilot's inner loop"
    )
    return result


# ---------------------------------------------------------------------- in-process simulation


def rss_mb(pid: int | str = "self") -> float:
    text = Path(f"/proc/{pid}/status").read_text()
    return int(re.search(r"VmRSS:\s+(\d+)", text).group(1)) / 1024.0  # type: ignore[union-attr]


def in_process(settings: BenchSettings) -> tuple[dict[str, Any], list[str]]:
    """Realtime factor of whole in-process runs per law, where the time goes, RSS growth."""
    from fcservice.evaluation.sim import simulate

    scenario = load_scenario(SCENARIO)
    factors: dict[str, float] = {}
    cpu_factors: dict[str, float] = {}
    figures: dict[str, Any] = {}
    for law in LAWS:
        duration = settings.sim_duration_headline if law == HEADLINE_LAW else settings.sim_duration_others
        simulated = duration if duration is not None else scenario.duration
        simulate(SCENARIO, law, duration=SETTLING_STEPS / RATE_HZ)  # loads the loop's and the law's kernels
        rss_before = rss_mb()
        started, cpu_started = time.perf_counter(), time.process_time()
        log = simulate(SCENARIO, law, duration=duration)
        cpu_factors[law] = float(len(log)) / RATE_HZ / (time.process_time() - cpu_started)
        wall = time.perf_counter() - started
        flown = float(len(log)) / RATE_HZ
        factors[law] = flown / wall
        progress(
            f"sim {SCENARIO} {law}: {flown:g} s in {wall:.1f} s wall = {factors[law]:.1f}x real time"
            + (" (diverged, stopped early)" if log.meta.get("diverged") else "")
        )
        if law == HEADLINE_LAW:
            figures["sim_time_share"] = {
                "control": float(np.sum(log.compute_time)) / wall,
                "plant_and_loop": 1.0 - float(np.sum(log.compute_time)) / wall,
            }
            figures["rss_growth_mb"] = {"in_process_sim": rss_mb() - rss_before}
            figures["sim_seconds"] = {HEADLINE_LAW: simulated}
    figures["sim_realtime_factor"] = factors
    figures["sim_realtime_factor_cpu"] = cpu_factors
    profiler = cProfile.Profile()
    profiler.enable()
    simulate(SCENARIO, HEADLINE_LAW, duration=1.0)
    profiler.disable()
    out = io.StringIO()
    pstats.Stats(profiler, stream=out).sort_stats("cumulative").print_stats(18)
    profile_lines = [line for line in out.getvalue().splitlines() if line.strip()]
    return figures, profile_lines
