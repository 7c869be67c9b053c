"""`fcservice bench` floors and peers: start-up times, the bare MAVLink transport floor between
two processes, and rotorpy's SE3 controller beside ours."""

from __future__ import annotations

import contextlib
import io
import json
import math
import multiprocessing
import resource
import socket
import subprocess
import sys
import time
from typing import Any

import numpy as np

from fcservice.bench.common import (
    HEADLINE_LAW,
    RATE_HZ,
    SCENARIO,
    BenchSettings,
    median_p99,
    progress,
)
from plant.scenario import load_scenario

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
_COMMANDS = {
    "python": ("-c", "pass"),
    "fcservice_help": ("-m", "fcservice", "--help"),
    "fcplant_help": ("-m", "plant", "--help"),
}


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
    done = subprocess.run(
        [sys.executable, "-c", _STARTUP_PROBE], capture_output=True, text=True, timeout=600, check=True
    )
    figures = json.loads(done.stdout)
    for name, arguments in _COMMANDS.items():
        figures[name], figures[f"{name}_cpu"] = _command_seconds(arguments)
    progress(
        f"start-up: import {figures['import_control']:.2f} s, warm-up {figures['warm_up']:.2f} s, "
        f"plant {figures['warm_up_plant']:.2f} s; fcservice --help {figures['fcservice_help']:.2f} s, "
        f"fcplant --help {figures['fcplant_help']:.2f} s (python alone {figures['python']:.2f} s)"
    )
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
                    reply = codec.set_attitude_target_encode(
                        message.time_usec // 1000, 1, 1, 0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.5
                    )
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
                odometry = codec.odometry_encode(
                    k * 4000,
                    1,
                    12,
                    0.0,
                    0.0,
                    -2.0,
                    [1.0, 0.0, 0.0, 0.0],
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    [math.nan] * 21,
                    [math.nan] * 21,
                )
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
    figures = median_p99(samples[50:], 1e6)
    progress(f"MAVLink ping-pong between two processes: median {figures['median']:.0f} µs")
    return {"mavlink_ping_pong_us": figures, "lockstep_floor_realtime_factor": 1e6 / RATE_HZ / figures["median"]}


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
    update = median_p99(times, 1e6)
    duration = settings.peer_duration or load_scenario(SCENARIO).duration
    vehicle = Multirotor(quad_params)
    environment = Environment(vehicle=vehicle, controller=controller, trajectory=trajectory, sim_rate=int(RATE_HZ))
    with contextlib.redirect_stdout(io.StringIO()):
        started = time.perf_counter()
        environment.run(t_final=duration, plot=False, animate_bool=False, verbose=False)
        wall = time.perf_counter() - started
    rtf = duration / wall
    progress(f"rotorpy: SE3Control.update {update['median']:.0f} µs, simulate {rtf:.1f}x real time")
    result: dict[str, Any] = {"rotorpy_se3_update_us": update, "rotorpy_simulate_realtime_factor": rtf}
    step = ours.get("control_step_us", {}).get(HEADLINE_LAW)
    if step:
        result["ratio_control_step_ours_over_rotorpy"] = step["median"] / update["median"]
    sim = ours.get("sim_realtime_factor", {}).get(HEADLINE_LAW)
    if sim:
        result["ratio_sim_speed_ours_over_rotorpy"] = sim / rtf
    return result, None
