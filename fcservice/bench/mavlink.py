"""`fcservice bench` over MAVLink: `fcservice run` against `fcplant` in lockstep and in real
time: the real-time factor, round trips, jitter, latency, CPU and memory per control period."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from fcservice.bench.common import (
    HEADLINE_LAW,
    RATE_HZ,
    REALTIME_RATES,
    SCENARIO,
    BenchSettings,
    median_p99,
    progress,
)
from fcservice.bench.kernels import rss_mb
from plant.link import free_local_port

# ---------------------------------------------------------------------- over MAVLink


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _mavlink_flight(folder: Path, rate: int, lockstep: bool, duration: float) -> dict[str, Any]:
    """Fly iv-eight (NNFOBC) with `fcservice run` against `fcplant`; both tlogs and the costs."""
    api, gcs = free_local_port(), free_local_port()
    plant_tlog = folder / "plant.tlog"
    plant_cmd = [
        sys.executable,
        "-m",
        "plant",
        "--rate",
        str(rate),
        "--api",
        f"127.0.0.1:{api}",
        "--api-bind",
        "127.0.0.1:0",
        "--gcs",
        f"127.0.0.1:{gcs}",
        "--gcs-bind",
        "127.0.0.1:0",
        "--scenario",
        SCENARIO,
        "--tlog",
        str(plant_tlog),
    ] + (["--lockstep"] if lockstep else [])
    service_cmd = [
        sys.executable,
        "-m",
        "fcservice",
        "run",
        "--vehicle",
        f"udpin:127.0.0.1:{api}",
        "--scenario",
        SCENARIO,
        "--law",
        HEADLINE_LAW,
        "--rate",
        str(rate),
        "--duration",
        f"{duration:g}",
        "--out",
        str(folder / "runs"),
    ]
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
                    rss.append(rss_mb(service.pid))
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
    return {
        "service_tlog": tlogs[-1],
        "plant_tlog": plant_tlog,
        "wall": wall,
        "rss": rss,
        "cpu": cpu,
        "cpu_samples": cpu_samples,
        "timed_out": timed_out,
        "timeout": timeout,
    }


_SCENARIO_DONE = "scenario done"  # what `fcservice run` prints when the scenario has been flown


def _ticks(service_tlog: Path) -> tuple[np.ndarray, np.ndarray, int]:
    """(wall time [s], scenario time [s]) of each FCTICK of the last scenario attempt, and
    how many attempts there were (a link loss restarts the scenario from t = 0)."""
    from plant.link import read_tlog

    rows = [
        (stamp, msg.time_usec * 1e-6)
        for stamp, msg in read_tlog(service_tlog)
        if msg.get_type() == "DEBUG_FLOAT_ARRAY" and msg.name == "FCTICK"
    ]
    if len(rows) < 3:
        raise RuntimeError(f"{service_tlog} holds {len(rows)} control ticks")
    a = np.asarray(rows)
    restarts = np.flatnonzero(np.diff(a[:, 1]) <= 0.0)
    last = a[restarts[-1] + 1 :] if len(restarts) else a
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
    return {
        "service": (inside[-1][1] - inside[0][1]) / ticks * 1e6,
        "plant": (inside[-1][2] - inside[0][2]) / ticks * 1e6,
    }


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
    return {
        "service": float(np.median(service)) * 1e3,
        "plant": float(np.median(plant)) * 1e3,
        "transport": float(np.median(transport)) * 1e3,
    }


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
        progress(f"lockstep flight over MAVLink: {settings.mavlink_duration:g} s of {SCENARIO} ...")
        try:
            flight = _mavlink_flight(folder, int(RATE_HZ), True, settings.mavlink_duration)
            wall, scenario_t, attempts["lockstep"] = _ticks(flight["service_tlog"])
            figures["lockstep_realtime_factor"] = float((scenario_t[-1] - scenario_t[0]) / (wall[-1] - wall[0]))
            figures["lockstep_round_trip_ms"] = median_p99(list(np.diff(wall)), 1e3)
            per_period["lockstep"] = _cpu_per_period(flight["cpu_samples"], wall)
            try:
                figures["lockstep_period_split_ms"] = _period_split(
                    flight["plant_tlog"], flight["service_tlog"], wall[0], wall[-1]
                )
            except RuntimeError as exc:
                figures["lockstep_period_split_ms"] = None
                unavailable["lockstep_period_split_ms"] = str(exc)
            if flight["timed_out"]:
                notes["lockstep"] = (
                    f"the scenario was not done after {flight['timeout']:.0f} s: figures of the ticks flown"
                )
            progress(
                f"lockstep: {figures['lockstep_realtime_factor']:.2f}x real time, round trip "
                f"{figures['lockstep_round_trip_ms']['median']:.2f} ms"
            )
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
            progress(f"real-time flight at {rate} Hz: {duration:g} s of {SCENARIO} ...")
            try:
                flight = _mavlink_flight(folder, rate, False, duration)
                wall, _, attempts[str(rate)] = _ticks(flight["service_tlog"])
                periods = np.diff(wall)
                deviation = np.abs(periods - 1.0 / rate) * 1e3
                jitter[str(rate)] = {
                    "p50": float(np.median(deviation)),
                    "p99": float(np.percentile(deviation, 99)),
                    "max": float(np.max(deviation)),
                    "late_ticks": float(np.sum(periods > 1.5 / rate)),
                }
                lat = _latencies(flight["plant_tlog"], wall[0], wall[-1]) * 1e3
                if len(lat) == 0:
                    raise RuntimeError("the plant's tlog shows no setpoint answering a state")
                latency[str(rate)] = {"p50": float(np.median(lat)), "p99": float(np.percentile(lat, 99))}
                cpu[str(rate)] = {k: 100.0 * v / flight["wall"] for k, v in flight["cpu"].items()}
                per_period[str(rate)] = _cpu_per_period(flight["cpu_samples"], wall)
                split = _period_split(flight["plant_tlog"], flight["service_tlog"], wall[0], wall[-1])
                latency_split[str(rate)] = {"service": split["service"], "transport": split["transport"]}
                if flight["timed_out"]:
                    notes[str(rate)] = (
                        f"the scenario was not done after {flight['timeout']:.0f} s: figures of the ticks flown"
                    )
                if "rss_service_mb" not in figures and len(flight["rss"]) >= 8:
                    # the first real-time flight: from after start-up (imports, first flight
                    # phases) to its end
                    rss = flight["rss"]
                    figures["rss_service_mb"] = {"after_start": rss[len(rss) // 4], "end": rss[-1]}
                progress(
                    f"real time {rate} Hz: jitter p99 {jitter[str(rate)]['p99']:.2f} ms, "
                    f"latency p99 {latency[str(rate)]['p99']:.2f} ms"
                )
            except (OSError, RuntimeError, TimeoutError, ValueError) as exc:
                jitter[str(rate)] = latency[str(rate)] = cpu[str(rate)] = None
                per_period[str(rate)] = latency_split[str(rate)] = None
                for key in ("loop_jitter_ms", "latency_ms", "cpu_percent", "cpu_us_per_period", "latency_split_ms"):
                    unavailable[f"{key}.{rate}"] = f"real-time flight failed: {exc}"
        figures.update(
            loop_jitter_ms=jitter,
            latency_ms=latency,
            cpu_percent=cpu,
            cpu_us_per_period=per_period,
            latency_split_ms=latency_split,
            mavlink_scenario_attempts=attempts,
        )
        for key, value in per_period.items():
            if value is None and f"cpu_us_per_period.{key}" not in unavailable:
                unavailable[f"cpu_us_per_period.{key}"] = "fewer than two CPU samples while the scenario flew"
    figures["mavlink_notes"] = notes
    return figures, unavailable
