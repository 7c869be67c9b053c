"""`fcservice bench`: what the control step, the simulator and the MAVLink loop cost (issue 7).

Each section measures one family of figures and returns plain numbers; a figure that cannot be
measured (a piece not built, a peer not installed, a MAVLink run skipped by ``--quick``) is
``None`` with its reason under ``unavailable``, never a guess. Progress goes to stderr; the
result is a markdown table, or with ``--json`` one JSON object whose top-level keys are:

    control_step_us          {law: {median, p99, cpu_median}}: FlightController.update, one
                             vehicle, torque output (all six subsystem laws + the cascade)
    batch_ns_per_run_step    {law: {N: ns}}: the same update over N independent runs, per run
    fractional_us            {oustaloup | grunwald_letnikov: {L: µs}}: one sample over the three
                             attitude subsystems; L = memory (GL) or samples already run (Oustaloup)
    physics_step_us          {simulator_step, simulator_step_thesis, autopilot_physics_step} (+ _cpu)
    sim_realtime_factor      {law: simulated s / wall s} of `fcservice.evaluation.sim.simulate`
    sim_realtime_factor_cpu  the same per CPU second of this process (waits for a core left out)
    sim_time_share           {control, plant_and_loop}: where the in-process run's time goes
    lockstep_realtime_factor scenario s / wall s of `fcservice run` against `fcplant --lockstep`
    lockstep_round_trip_ms   {median, p99}: wall time per control period in lockstep
    lockstep_period_split_ms {service, plant, transport}: medians of where a lockstep period goes
    startup_s                {import_control, warm_up, warm_up_plant}: in a fresh process, importing the
                             controller library, `cascade.warm_up` (every law's kernels from numba's
                             cache) and `plant.warm_up.warm_up` (the plant's); {python, fcservice_help,
                             fcplant_help} (+ _cpu): medians of a fresh `python -c pass`,
                             `fcservice --help` and `fcplant --help` run to their end
    mavlink_ping_pong_us     {median, p99}: one ODOMETRY → SET_ATTITUDE_TARGET exchange between two
                             bare Python processes over UDP (pymavlink, blocking sockets, no work)
    lockstep_floor_realtime_factor  the control period / that median: the lockstep factor two Python
                             processes could reach over UDP with zero cost for control and physics
    loop_jitter_ms           {rate: {p50, p99, max, late_ticks}}: real-time control period − nominal
    latency_ms               {rate: {p50, p99}}: ODOMETRY sent → next setpoint received, plant clock
    latency_split_ms         {rate: {service, transport}}: medians of that latency's two parts
    cpu_percent              {rate: {service, plant}}: CPU time / wall time of each process
    cpu_us_per_period        {lockstep | rate: {service, plant}}: CPU µs per control period while
                             the scenario flew
    mavlink_notes            {lockstep | rate: text} where a flight did not end in time
    mavlink_scenario_attempts {lockstep | rate: n}: the figures above are of the last attempt
    rss_growth_mb            {in_process_sim, service_realtime}: service_realtime from after start-up to
                             the end of the 250 Hz real-time flight (--memory-minutes, 10 by default)
    peers                    rotorpy's SE3Control.update and simulate, and our ratios to them
    campaign                 {run_step_us, cpu_step_us, run_step_load {law: {runs: µs | load}},
                             workers {wall_s_1, wall_s_2, speedup, load_1, load_2},
                             projection {runs, wall_s, realtime_factor, projected_8000_runs_min, load}}:
                             the batched campaign path (`fcservice.campaign.bench`); needs the
                             [campaign] extra; ``--section campaign`` runs it alone
    targets                  {figure: target}; unavailable {figure: reason}; meta (machine, run)

Benchmarks are not tests: the figures are medians from one run on a noisy shared machine, so
`docs/performance.md` quotes them with the command that produced them.
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import io
import json
import math
import multiprocessing
import os
import platform
import pstats
import re
import resource
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from fcservice.control import fractional
from fcservice.control.cascade import FlightController
from fcservice.control.laws import LAWS
from fcservice.control.types import Reference, VehicleState
from fcservice.control.vehicle import NominalVehicle
from fcservice.errors import UserError
from fcservice.guidance import reference_series
from plant.params import VehicleParams
from plant.scenario import load_scenario
from plant.simulator import Simulator
from plant.link import free_local_port

__all__ = ["BenchSettings", "TARGETS", "configure", "format_markdown", "measure", "run"]

SCENARIO = "iv-eight"
HEADLINE_LAW = "nnfobc"
BATCH_SIZES = (1, 100, 10_000)
MEMORIES = (100, 1_000, 10_000)
RATE_HZ = 250.0
REALTIME_RATES = (250, 500)
# steps run before timing: the first calls load the kernels and build the laws' states, and
# the first few updates of a new controller are its start transient, not its steady cost
_SETTLING_STEPS = 10

#: The targets of issue 7: (figure path, "<=" or ">=", value).
TARGETS: dict[str, tuple[str, float]] = {
    "control_step_us.*.median": ("<=", 50.0),
    "batch_ns_per_run_step.*.10000": ("<=", 1000.0),
    f"sim_realtime_factor.{HEADLINE_LAW}": (">=", 100.0),
    "lockstep_realtime_factor": (">=", 20.0),
    "latency_ms.*.p99": ("<=", 2.0),
    "startup_s.fcservice_help": ("<=", 0.5),
    "startup_s.fcplant_help": ("<=", 0.5),
    "campaign.run_step_us.*.10000": ("<=", 1.0),                 # issue 18
    "campaign.projection.projected_8000_runs_min": ("<=", 10.0),
}


class BenchSettings:
    """How long each section runs: ``quick`` for CI (well under a minute), else full."""

    def __init__(self, quick: bool, memory_minutes: float = 10.0) -> None:
        self.quick = quick
        self.control_samples = 100 if quick else 2000
        self.batch_repeats = 2 if quick else 15
        self.fractional_samples = 100 if quick else 2000
        self.physics_steps = 1000 if quick else 20_000
        self.sim_duration_headline: float | None = 1.0 if quick else None  # None: the scenario's 60 s
        self.sim_duration_others = 0.2 if quick else 10.0
        self.peer_duration: float | None = 0.5 if quick else None
        self.mavlink = not quick
        self.mavlink_duration = 60.0
        self.ping_pongs = 500 if quick else 5000
        # the first real-time flight is also the memory flight: RSS after start-up and at its end
        self.memory_flight = 60.0 * memory_minutes


def _progress(text: str) -> None:
    print(f"bench: {text}", file=sys.stderr, flush=True)


def _median_p99(samples_s: list[float], scale: float) -> dict[str, float]:
    a = np.asarray(samples_s) * scale
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99))}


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
        result[law] = _median_p99(times[_SETTLING_STEPS:], 1e6)
        # CPU time leaves out the time this process waited for a core (the machine is shared)
        result[law]["cpu_median"] = float(np.median(cpu_times[_SETTLING_STEPS:])) * 1e6
        _progress(f"control step {law}: median {result[law]['median']:.0f} µs")
    return result


def batch_step(settings: BenchSettings) -> dict[str, dict[str, float]]:
    """The same update over N independent runs: wall time per run and step [ns]."""
    result: dict[str, dict[str, float]] = {law: {} for law in LAWS}
    for n in BATCH_SIZES:
        inputs = _flight_inputs(settings.batch_repeats + _SETTLING_STEPS, batch=n)
        for law in LAWS:
            controller = FlightController(law=law, output="torque", rate_hz=RATE_HZ, vehicle=NominalVehicle())
            for t, state, reference in inputs[:_SETTLING_STEPS]:
                controller.update(t, state, reference)
            times = []
            for t, state, reference in inputs[_SETTLING_STEPS:]:
                started = time.perf_counter()
                controller.update(t, state, reference)
                times.append(time.perf_counter() - started)
            result[law][str(n)] = float(np.median(times)) / n * 1e9
        _progress(f"batch N={n}: {result[HEADLINE_LAW][str(n)]:.0f} ns per run-step ({HEADLINE_LAW})")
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
    _progress(f"fractional: Oustaloup {result['oustaloup']['10000']:.1f} µs, "
              f"GL(L=10000) {result['grunwald_letnikov']['10000']:.1f} µs per sample")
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
        for _ in range(_SETTLING_STEPS):  # the first call loads the kernels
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
    for _ in range(_SETTLING_STEPS):
        core.step(setpoint)
    started, cpu_started = time.perf_counter(), time.process_time()
    for _ in range(periods):
        core.step(setpoint)
    steps = round(periods / RATE_HZ / simulator.dt)
    result["autopilot_physics_step_cpu"] = (time.process_time() - cpu_started) / steps * 1e6
    result["autopilot_physics_step"] = (time.perf_counter() - started) / steps * 1e6
    _progress(f"physics: {result['simulator_step']:.1f} µs per step, "
              f"{result['autopilot_physics_step']:.1f} µs with the autopilot's inner loop")
    return result


# ---------------------------------------------------------------------- in-process simulation


def _rss_mb(pid: int | str = "self") -> float:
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
        simulate(SCENARIO, law, duration=_SETTLING_STEPS / RATE_HZ)  # loads the loop's and the law's kernels
        rss_before = _rss_mb()
        started, cpu_started = time.perf_counter(), time.process_time()
        log = simulate(SCENARIO, law, duration=duration)
        cpu_factors[law] = float(len(log)) / RATE_HZ / (time.process_time() - cpu_started)
        wall = time.perf_counter() - started
        flown = float(len(log)) / RATE_HZ
        factors[law] = flown / wall
        _progress(f"sim {SCENARIO} {law}: {flown:g} s in {wall:.1f} s wall = {factors[law]:.1f}x real time"
                  + (" (diverged, stopped early)" if log.meta.get("diverged") else ""))
        if law == HEADLINE_LAW:
            figures["sim_time_share"] = {"control": float(np.sum(log.compute_time)) / wall,
                                         "plant_and_loop": 1.0 - float(np.sum(log.compute_time)) / wall}
            figures["rss_growth_mb"] = {"in_process_sim": _rss_mb() - rss_before}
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


# ---------------------------------------------------------------------- over MAVLink


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _mavlink_flight(folder: Path, rate: int, lockstep: bool, duration: float) -> dict[str, Any]:
    """Fly iv-eight (NNFOBC) with `fcservice run` against `fcplant`; both tlogs and the costs."""
    api, gcs = free_local_port(), free_local_port()
    plant_tlog = folder / "plant.tlog"
    plant_cmd = [sys.executable, "-m", "plant", "--rate", str(rate), "--api", f"127.0.0.1:{api}",
                 "--api-bind", "127.0.0.1:0", "--gcs", f"127.0.0.1:{gcs}", "--gcs-bind", "127.0.0.1:0",
                 "--scenario", SCENARIO, "--tlog", str(plant_tlog)] + (["--lockstep"] if lockstep else [])
    service_cmd = [sys.executable, "-m", "fcservice", "run", "--vehicle", f"udpin:127.0.0.1:{api}",
                   "--scenario", SCENARIO, "--law", HEADLINE_LAW, "--rate", str(rate),
                   "--duration", f"{duration:g}", "--out", str(folder / "runs")]
    with (folder / "plant.log").open("wb") as plant_log, (folder / "service.log").open("wb") as service_log:
        plant = subprocess.Popen(plant_cmd, stdout=plant_log, stderr=subprocess.STDOUT)
        started = time.perf_counter()
        service = subprocess.Popen(service_cmd, stdout=service_log, stderr=subprocess.STDOUT)
        rss: list[float] = []
        cpu = {"service": 0.0, "plant": 0.0}
        cpu_samples: list[tuple[float, float, float]] = []  # (UNIX time, service CPU s, plant CPU s)
        # take-off, hold and landing come on top, and a link loss restarts the scenario
        timeout = 60.0 + duration * (30.0 if lockstep else 4.0)
        timed_out = False
        try:
            while service.poll() is None:
                if time.perf_counter() - started > timeout:
                    timed_out = True
                    break
                if _SCENARIO_DONE in (folder / "service.log").read_text(errors="replace"):
                    break  # what follows (landing) is not measured
                with contextlib.suppress(OSError):
                    rss.append(_rss_mb(service.pid))
                    cpu["service"] = _cpu_seconds(service.pid)
                    cpu["plant"] = _cpu_seconds(plant.pid)
                    cpu_samples.append((time.time(), cpu["service"], cpu["plant"]))
                time.sleep(0.5)
        finally:
            wall = time.perf_counter() - started
            for process in (service, plant):
                if process.poll() is None:
                    process.terminate()
                    try:
                        process.wait(5.0)
                    except subprocess.TimeoutExpired:
                        process.kill()
                        process.wait()
    tlogs = sorted((folder / "runs").glob("*/flight.tlog"))
    if not tlogs:
        raise RuntimeError(f"the service wrote no flight.tlog (exit {service.returncode}); see {folder}")
    return {"service_tlog": tlogs[-1], "plant_tlog": plant_tlog, "wall": wall, "rss": rss, "cpu": cpu,
            "cpu_samples": cpu_samples, "timed_out": timed_out, "timeout": timeout}


_SCENARIO_DONE = "scenario done"   # what `fcservice run` prints when the scenario has been flown


def _ticks(service_tlog: Path) -> tuple[np.ndarray, np.ndarray, int]:
    """(wall time [s], scenario time [s]) of each FCTICK of the last scenario attempt, and
    how many attempts there were (a link loss restarts the scenario from t = 0)."""
    from plant.link import read_tlog

    rows = [(stamp, msg.time_usec * 1e-6) for stamp, msg in read_tlog(service_tlog)
            if msg.get_type() == "DEBUG_FLOAT_ARRAY" and msg.name == "FCTICK"]
    if len(rows) < 3:
        raise RuntimeError(f"{service_tlog} holds {len(rows)} control ticks")
    a = np.asarray(rows)
    restarts = np.flatnonzero(np.diff(a[:, 1]) <= 0.0)
    last = a[restarts[-1] + 1:] if len(restarts) else a
    if len(last) < 3:
        raise RuntimeError(f"the last scenario attempt in {service_tlog} has {len(last)} ticks")
    return last[:, 0], last[:, 1], len(restarts) + 1


def _latencies(plant_tlog: Path, t_from: float, t_to: float) -> np.ndarray:
    """For each setpoint the plant received, wall time since its latest ODOMETRY went out [s].

    Both stamps are the plant's own tlog clock, so no clock offset between processes enters.
    """
    from plant.link import read_tlog

    setpoints = {"SET_ATTITUDE_TARGET", "SET_ACTUATOR_CONTROL_TARGET", "SET_POSITION_TARGET_LOCAL_NED"}
    last_state: float | None = None
    latencies = []
    for stamp, msg in read_tlog(plant_tlog):
        kind = msg.get_type()
        if kind == "ODOMETRY":
            last_state = stamp
        elif kind in setpoints and last_state is not None and t_from <= stamp <= t_to:
            latencies.append(stamp - last_state)
            last_state = None  # one answer per state; repeats of a setpoint are not answers
    return np.asarray(latencies)


def _cpu_per_period(samples: list[tuple[float, float, float]], wall: np.ndarray) -> dict[str, float] | None:
    """CPU µs per control period of each process while the scenario flew (its FCTICK wall
    span): the CPU-time slope between the samples inside it, so start-up and landing stay out."""
    inside = [row for row in samples if wall[0] <= row[0] <= wall[-1]]
    if len(inside) < 2 or inside[-1][0] <= inside[0][0]:
        return None
    span = inside[-1][0] - inside[0][0]
    ticks = float(len(wall) - 1) / float(wall[-1] - wall[0]) * span
    return {"service": (inside[-1][1] - inside[0][1]) / ticks * 1e6,
            "plant": (inside[-1][2] - inside[0][2]) / ticks * 1e6}


def _period_split(plant_tlog: Path, service_tlog: Path, t_from: float, t_to: float) -> dict[str, float]:
    """Where one control period's wall time goes, medians [ms], from the two tlogs.

    Both processes stamp their tlogs with the same host clock (time.time), so the stamps
    compare across them: ``service`` is ODOMETRY received → setpoint sent (the service's
    tlog), ``plant`` is setpoint received → the next ODOMETRY sent, and ``transport`` the
    two UDP hops with the wake-ups of both event loops (the plant's state → setpoint latency
    minus the service's share).
    """
    from plant.link import read_tlog

    setpoints = {"SET_ATTITUDE_TARGET", "SET_ACTUATOR_CONTROL_TARGET"}
    answered: dict[int, float] = {}  # ODOMETRY time_usec → service time to its setpoint [s]
    received: tuple[int, float] | None = None
    for stamp, msg in read_tlog(service_tlog):
        kind = msg.get_type()
        if kind == "ODOMETRY":
            received = (msg.time_usec, stamp)
        elif kind in setpoints and received is not None:
            answered.setdefault(received[0], stamp - received[1])
            received = None
    service, plant, transport = [], [], []
    sent: tuple[int, float] | None = None  # the latest ODOMETRY out (time_usec, stamp)
    setpoint_in: float | None = None
    for stamp, msg in read_tlog(plant_tlog):
        kind = msg.get_type()
        if kind == "ODOMETRY" and (sent is None or msg.time_usec != sent[0]):  # not the GCS copy
            if setpoint_in is not None and t_from <= stamp <= t_to:
                plant.append(stamp - setpoint_in)
            sent, setpoint_in = (msg.time_usec, stamp), None
        elif kind in setpoints and sent is not None and setpoint_in is None:
            setpoint_in = stamp
            share = answered.get(sent[0])
            if share is not None and t_from <= stamp <= t_to:
                service.append(share)
                transport.append(stamp - sent[1] - share)
    if not (service and plant):
        raise RuntimeError("the tlogs hold no matching ODOMETRY → setpoint pairs")
    return {"service": float(np.median(service)) * 1e3, "plant": float(np.median(plant)) * 1e3,
            "transport": float(np.median(transport)) * 1e3}


def over_mavlink(settings: BenchSettings) -> tuple[dict[str, Any], dict[str, str]]:
    figures: dict[str, Any] = {}
    unavailable: dict[str, str] = {}
    attempts: dict[str, int] = {}
    notes: dict[str, str] = {}
    per_period: dict[str, Any] = {}
    latency_split: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="fcbench-") as tmp:
        folder = Path(tmp) / "lockstep"
        folder.mkdir()
        _progress(f"lockstep flight over MAVLink: {settings.mavlink_duration:g} s of {SCENARIO} ...")
        try:
            flight = _mavlink_flight(folder, int(RATE_HZ), True, settings.mavlink_duration)
            wall, scenario_t, attempts["lockstep"] = _ticks(flight["service_tlog"])
            figures["lockstep_realtime_factor"] = float((scenario_t[-1] - scenario_t[0]) / (wall[-1] - wall[0]))
            figures["lockstep_round_trip_ms"] = _median_p99(list(np.diff(wall)), 1e3)
            per_period["lockstep"] = _cpu_per_period(flight["cpu_samples"], wall)
            try:
                figures["lockstep_period_split_ms"] = _period_split(flight["plant_tlog"], flight["service_tlog"],
                                                                    wall[0], wall[-1])
            except RuntimeError as exc:
                figures["lockstep_period_split_ms"] = None
                unavailable["lockstep_period_split_ms"] = str(exc)
            if flight["timed_out"]:
                notes["lockstep"] = f"the scenario was not done after {flight['timeout']:.0f} s: figures of the ticks flown"
            _progress(f"lockstep: {figures['lockstep_realtime_factor']:.2f}x real time, round trip "
                      f"{figures['lockstep_round_trip_ms']['median']:.2f} ms")
        except (OSError, RuntimeError, TimeoutError) as exc:
            for key in ("lockstep_realtime_factor", "lockstep_round_trip_ms", "lockstep_period_split_ms"):
                figures[key] = None
                unavailable[key] = f"lockstep flight failed: {exc}"
        jitter: dict[str, Any] = {}
        latency: dict[str, Any] = {}
        cpu: dict[str, Any] = {}
        for rate in REALTIME_RATES:
            folder = Path(tmp) / f"realtime-{rate}"
            folder.mkdir()
            duration = settings.memory_flight if rate == REALTIME_RATES[0] else settings.mavlink_duration
            _progress(f"real-time flight at {rate} Hz: {duration:g} s of {SCENARIO} ...")
            try:
                flight = _mavlink_flight(folder, rate, False, duration)
                wall, _, attempts[str(rate)] = _ticks(flight["service_tlog"])
                periods = np.diff(wall)
                deviation = np.abs(periods - 1.0 / rate) * 1e3
                jitter[str(rate)] = {"p50": float(np.median(deviation)), "p99": float(np.percentile(deviation, 99)),
                                     "max": float(np.max(deviation)),
                                     "late_ticks": float(np.sum(periods > 1.5 / rate))}
                lat = _latencies(flight["plant_tlog"], wall[0], wall[-1]) * 1e3
                if len(lat) == 0:
                    raise RuntimeError("the plant's tlog shows no setpoint answering a state")
                latency[str(rate)] = {"p50": float(np.median(lat)), "p99": float(np.percentile(lat, 99))}
                cpu[str(rate)] = {k: 100.0 * v / flight["wall"] for k, v in flight["cpu"].items()}
                per_period[str(rate)] = _cpu_per_period(flight["cpu_samples"], wall)
                split = _period_split(flight["plant_tlog"], flight["service_tlog"], wall[0], wall[-1])
                latency_split[str(rate)] = {"service": split["service"], "transport": split["transport"]}
                if flight["timed_out"]:
                    notes[str(rate)] = (f"the scenario was not done after {flight['timeout']:.0f} s: "
                                        "figures of the ticks flown")
                if "rss_service_mb" not in figures and len(flight["rss"]) >= 8:
                    # the first real-time flight: from after start-up (imports, first flight
                    # phases) to its end
                    rss = flight["rss"]
                    figures["rss_service_mb"] = {"after_start": rss[len(rss) // 4], "end": rss[-1]}
                _progress(f"real time {rate} Hz: jitter p99 {jitter[str(rate)]['p99']:.2f} ms, "
                          f"latency p99 {latency[str(rate)]['p99']:.2f} ms")
            except (OSError, RuntimeError, TimeoutError, ValueError) as exc:
                jitter[str(rate)] = latency[str(rate)] = cpu[str(rate)] = None
                per_period[str(rate)] = latency_split[str(rate)] = None
                for key in ("loop_jitter_ms", "latency_ms", "cpu_percent", "cpu_us_per_period", "latency_split_ms"):
                    unavailable[f"{key}.{rate}"] = f"real-time flight failed: {exc}"
        figures.update(loop_jitter_ms=jitter, latency_ms=latency, cpu_percent=cpu,
                       cpu_us_per_period=per_period, latency_split_ms=latency_split,
                       mavlink_scenario_attempts=attempts)
        for key, value in per_period.items():
            if value is None and f"cpu_us_per_period.{key}" not in unavailable:
                unavailable[f"cpu_us_per_period.{key}"] = "fewer than two CPU samples while the scenario flew"
    figures["mavlink_notes"] = notes
    return figures, unavailable


# ---------------------------------------------------------------------- start-up

_STARTUP_PROBE = """
import json, time
started = time.perf_counter()
from fcservice.control.cascade import warm_up
imported = time.perf_counter()
warm_up()
warmed = time.perf_counter()
from plant.warm_up import warm_up as warm_up_plant
warm_up_plant()
print(json.dumps({"import_control": imported - started, "warm_up": warmed - imported,
                  "warm_up_plant": time.perf_counter() - warmed}))
"""


# fresh processes timed per command line; their median is the figure
_COMMAND_RUNS = 5
_COMMANDS = {"python": ("-c", "pass"), "fcservice_help": ("-m", "fcservice", "--help"),
             "fcplant_help": ("-m", "plant", "--help")}


def _command_seconds(arguments: tuple[str, ...]) -> tuple[float, float]:
    """Median wall and CPU seconds of a fresh interpreter running `arguments` to its end."""
    walls, cpus = [], []
    for _ in range(_COMMAND_RUNS):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        started = time.perf_counter()
        subprocess.run([sys.executable, *arguments], capture_output=True, timeout=120, check=True)
        walls.append(time.perf_counter() - started)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpus.append(after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime)
    return float(np.median(walls)), float(np.median(cpus))


def startup() -> dict[str, float]:
    """What a new process pays before its first control tick: the import and the kernels (from
    numba's cache: this process has compiled them already); and what a user waits for the
    commands' help (the bare interpreter beside them: what no import can save)."""
    done = subprocess.run([sys.executable, "-c", _STARTUP_PROBE], capture_output=True, text=True, timeout=600,
                          check=True)
    figures = json.loads(done.stdout)
    for name, arguments in _COMMANDS.items():
        figures[name], figures[f"{name}_cpu"] = _command_seconds(arguments)
    _progress(f"start-up: import {figures['import_control']:.2f} s, warm-up {figures['warm_up']:.2f} s, "
              f"plant {figures['warm_up_plant']:.2f} s; fcservice --help {figures['fcservice_help']:.2f} s, "
              f"fcplant --help {figures['fcplant_help']:.2f} s (python alone {figures['python']:.2f} s)")
    return figures


# ---------------------------------------------------------------------- transport floor


def _mavlink_codec() -> Any:
    from pymavlink.dialects.v20 import common

    return common.MAVLink(None, srcSystem=1, srcComponent=1)


def _echo_setpoints(connection: Any) -> None:
    """The other process of `transport_floor`: answers every ODOMETRY with a SET_ATTITUDE_TARGET,
    doing nothing else, until it receives an empty datagram."""
    codec = _mavlink_codec()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        connection.send(sock.getsockname()[1])
        while True:
            data, peer = sock.recvfrom(512)
            if not data:
                return
            for message in codec.parse_buffer(data) or []:
                if message.get_type() == "ODOMETRY":
                    reply = codec.set_attitude_target_encode(message.time_usec // 1000, 1, 1, 0,
                                                             [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.5)
                    sock.sendto(reply.pack(codec), peer)


def transport_floor(settings: BenchSettings) -> dict[str, Any]:
    """What one lockstep exchange costs with nothing else to do: the floor under
    `lockstep_round_trip_ms` for two Python processes on this machine."""
    context = multiprocessing.get_context("spawn")
    here, there = context.Pipe()
    peer = context.Process(target=_echo_setpoints, args=(there,), daemon=True)
    peer.start()
    codec = _mavlink_codec()
    samples = []
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        try:
            if not here.poll(30.0):
                raise RuntimeError("the echo process did not start")
            address = ("127.0.0.1", here.recv())
            sock.settimeout(5.0)
            for k in range(settings.ping_pongs):
                odometry = codec.odometry_encode(k * 4000, 1, 12, 0.0, 0.0, -2.0, [1.0, 0.0, 0.0, 0.0],
                                                 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, [math.nan] * 21, [math.nan] * 21)
                started = time.perf_counter()
                sock.sendto(odometry.pack(codec), address)
                while not any(m.get_type() == "SET_ATTITUDE_TARGET" for m in codec.parse_buffer(sock.recv(512)) or []):
                    pass
                samples.append(time.perf_counter() - started)
        finally:
            sock.sendto(b"", address)
            peer.join(5.0)
            if peer.is_alive():
                peer.kill()
    figures = _median_p99(samples[50:], 1e6)
    _progress(f"MAVLink ping-pong between two processes: median {figures['median']:.0f} µs")
    return {"mavlink_ping_pong_us": figures,
            "lockstep_floor_realtime_factor": 1e6 / RATE_HZ / figures["median"]}


# ---------------------------------------------------------------------- peers


def peers(settings: BenchSettings, ours: dict[str, Any]) -> tuple[dict[str, Any] | None, str | None]:
    """rotorpy's SE3Control.update and its simulate on a figure-eight of the same length."""
    try:
        from rotorpy.controllers.quadrotor_control import SE3Control
        from rotorpy.environments import Environment
        from rotorpy.trajectories.lissajous_traj import TwoDLissajous
        from rotorpy.vehicles.crazyflie_params import quad_params
        from rotorpy.vehicles.multirotor import Multirotor
    except ImportError as exc:
        return None, f"rotorpy is not installed (pip install rotorpy): {exc}"
    controller = SE3Control(quad_params)
    trajectory = TwoDLissajous(A=1.0, B=1.0, a=1, b=2, height=1.0)
    state = {"x": np.zeros(3), "v": np.zeros(3), "q": np.array([0.0, 0.0, 0.0, 1.0]), "w": np.zeros(3)}
    times = []
    for k in range(settings.control_samples):
        t = k / RATE_HZ
        flat = trajectory.update(t)
        started = time.perf_counter()
        controller.update(t, state, flat)
        times.append(time.perf_counter() - started)
    update = _median_p99(times, 1e6)
    duration = settings.peer_duration or load_scenario(SCENARIO).duration
    vehicle = Multirotor(quad_params)
    environment = Environment(vehicle=vehicle, controller=controller, trajectory=trajectory, sim_rate=int(RATE_HZ))
    with contextlib.redirect_stdout(io.StringIO()):
        started = time.perf_counter()
        environment.run(t_final=duration, plot=False, animate_bool=False, verbose=False)
        wall = time.perf_counter() - started
    rtf = duration / wall
    _progress(f"rotorpy: SE3Control.update {update['median']:.0f} µs, simulate {rtf:.1f}x real time")
    result: dict[str, Any] = {"rotorpy_se3_update_us": update, "rotorpy_simulate_realtime_factor": rtf}
    step = ours.get("control_step_us", {}).get(HEADLINE_LAW)
    if step:
        result["ratio_control_step_ours_over_rotorpy"] = step["median"] / update["median"]
    sim = ours.get("sim_realtime_factor", {}).get(HEADLINE_LAW)
    if sim:
        result["ratio_sim_speed_ours_over_rotorpy"] = sim / rtf
    return result, None


# ---------------------------------------------------------------------- the whole run


def campaign(settings: BenchSettings) -> tuple[dict[str, Any] | None, str | None]:
    """The campaign section (`fcservice.campaign.bench`), or None and why."""
    from fcservice.campaign.command import require_extra

    try:
        require_extra()
    except UserError as exc:
        return None, str(exc)
    from fcservice.campaign.bench import campaign_section

    return campaign_section(settings.quick, _progress), None


def _meta(settings: BenchSettings) -> dict[str, Any]:
    return {"quick": settings.quick, "python": platform.python_version(), "numpy": np.__version__,
            "machine": f"{platform.machine()}, {os.cpu_count()} cores ({platform.processor() or 'unknown cpu'})",
            "load_average": list(os.getloadavg()), "scenario": SCENARIO, "rate_hz": RATE_HZ,
            "memory_flight_s": None if settings.quick else settings.memory_flight,
            "utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def measure(settings: BenchSettings) -> dict[str, Any]:
    """Every figure of issue 7 (or None with a reason); `profile` holds the cProfile lines."""
    result: dict[str, Any] = {"meta": _meta(settings), "targets": {k: f"{op} {v:g}" for k, (op, v) in TARGETS.items()}}
    unavailable: dict[str, str] = {}
    result["control_step_us"] = control_step(settings)
    result["batch_ns_per_run_step"] = batch_step(settings)
    result["fractional_us"] = fractional_operators(settings)
    result["physics_step_us"] = physics_step(settings)
    figures, profile = in_process(settings)
    result.update(figures)
    result["startup_s"] = startup()
    result.update(transport_floor(settings))
    if settings.mavlink:
        figures, missing = over_mavlink(settings)
        result.update(figures)
        unavailable.update(missing)
        service_rss = result.pop("rss_service_mb", None)
        if service_rss is not None:
            result["rss_growth_mb"]["service_realtime"] = service_rss["end"] - service_rss["after_start"]
        else:
            result["rss_growth_mb"]["service_realtime"] = None
            unavailable["rss_growth_mb.service_realtime"] = "the real-time flight did not run long enough"
    else:
        reason = "not run with --quick (each MAVLink flight takes minutes here)"
        for key in ("lockstep_realtime_factor", "lockstep_round_trip_ms", "lockstep_period_split_ms",
                    "loop_jitter_ms", "latency_ms", "cpu_percent", "cpu_us_per_period", "latency_split_ms",
                    "mavlink_scenario_attempts"):
            result[key] = None
            unavailable[key] = reason
        result["rss_growth_mb"]["service_realtime"] = None
        unavailable["rss_growth_mb.service_realtime"] = reason
    result["campaign"], reason = campaign(settings)
    if reason is not None:
        unavailable["campaign"] = reason
    result["peers"], reason = peers(settings, result)
    if reason is not None:
        unavailable["peers"] = reason
    _drop_non_finite(result, unavailable)
    result["unavailable"] = unavailable
    result["profile"] = profile
    return result


def _drop_non_finite(tree: dict[str, Any], unavailable: dict[str, str], prefix: str = "") -> None:
    """A figure that came out NaN or infinite (no samples) becomes None with that reason."""
    for key, value in tree.items():
        path = f"{prefix}.{key}" if prefix else key
        if path in ("meta", "targets", "profile", "mavlink_notes"):
            continue
        if isinstance(value, dict):
            _drop_non_finite(value, unavailable, path)
        elif isinstance(value, float) and not math.isfinite(value):
            tree[key] = None
            unavailable[path] = "the measurement gave no finite value (no samples)"


def _leaves(value: Any, prefix: str = "") -> list[tuple[str, Any]]:
    if isinstance(value, dict):
        return [leaf for key, sub in value.items() for leaf in _leaves(sub, f"{prefix}.{key}" if prefix else key)]
    return [(prefix, value)]


def _target_for(path: str) -> tuple[str, float] | None:
    for pattern, target in TARGETS.items():
        if re.fullmatch(pattern.replace(".", r"\.").replace("*", r"[^.]+"), path):
            return target
    return None


def format_markdown(result: dict[str, Any]) -> str:
    """The figures as one markdown table (figure, value, target, met)."""
    lines = ["| figure | value | target | met |", "|---|---:|---|---|"]
    skip = {"meta", "targets", "unavailable", "profile", "mavlink_notes"}
    for key, value in result.items():
        if key in skip:
            continue
        for path, leaf in _leaves(value, key):
            target = _target_for(path)
            if leaf is None:
                reason = result["unavailable"].get(path) or next(
                    (r for k, r in result["unavailable"].items() if path.startswith(k)), "")
                lines.append(f"| {path} | n/a | {'' if target is None else f'{target[0]} {target[1]:g}'} | {reason} |")
                continue
            met = ""
            if target is not None:
                op, bound = target
                ok = leaf <= bound if op == "<=" else leaf >= bound
                ratio = (bound / leaf if op == "<=" else leaf / bound) if leaf else math.inf
                met = f"{'yes' if ok else 'no'} ({ratio:.2g}x)"
            lines.append(f"| {path} | {leaf:.4g} | {'' if target is None else f'{target[0]} {target[1]:g}'} | {met} |")
    meta = result["meta"]
    for flight, note in result.get("mavlink_notes", {}).items():
        lines.append(f"\n{flight}: {note}")
    lines.append("")
    lines.append(f"{meta['machine']}, Python {meta['python']}, numpy {meta['numpy']}, load {meta['load_average']}, "
                 f"{meta['utc']}{' (--quick)' if meta['quick'] else ''}")
    return "\n".join(lines)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true",
                        help="short runs, no MAVLink flights (the CI smoke; well under a minute)")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    parser.add_argument("--profile", action="store_true",
                        help="also print the cProfile of a 1 s in-process run to stderr")
    parser.add_argument("--memory-minutes", type=float, default=10.0, metavar="M",
                        help="length of the 250 Hz real-time flight that also measures the service's "
                             "memory (default 10)")
    parser.add_argument("--section", choices=("all", "campaign"), default="all",
                        help="campaign: only the campaign section (batched runs, Dask workers)")


def run(args: argparse.Namespace) -> int:
    if not args.memory_minutes > 0:
        raise UserError(f"--memory-minutes must be > 0, got {args.memory_minutes:g}")
    settings = BenchSettings(quick=args.quick, memory_minutes=args.memory_minutes)
    if args.section == "campaign":
        figures, reason = campaign(settings)
        if reason is not None:
            raise UserError(reason)
        result = {"meta": _meta(settings), "targets": {k: f"{op} {v:g}" for k, (op, v) in TARGETS.items()},
                  "campaign": figures, "unavailable": {}, "profile": []}
        _drop_non_finite(result, result["unavailable"])
    else:
        result = measure(settings)
    if args.profile:
        print("\n".join(result["profile"]), file=sys.stderr)
    if args.json:
        print(json.dumps(result, allow_nan=False))
    else:
        print(format_markdown(result))
    return 0
