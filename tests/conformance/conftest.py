"""The vehicles the conformance suite judges alike: fcplant at px4 fidelity and real PX4 SITL;
fcplant --autopilot ardupilot and real ArduCopter SITL (``FCS_ARDUPILOT_SITL``, the same way).

Each is started once for the suite's module, a fresh vehicle, probed through one
:class:`Vehicle` client (PX4 answers the first peer that writes to its API port, so the client
stays), and stopped when the module is done — not left running through the rest of a full
test session. The PX4 half needs ``FCS_PX4_SITL``: the path of a ``run`` script such as
``../shared/px4-sitl/run`` (``run WORKDIR [INSTANCE]``); without it those tests skip, saying so.
``FCS_PX4_INSTANCE`` picks the SITL instance (default 0: API port 14580). PX4 runs in real time:
the suite measures rates, time-outs and the land detector's timing in wall time.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Iterator

import pytest
from pymavlink.dialects.v20 import common as mavlink

from support.px4_sitl import runnable_sitl
from support.sitl_script import sitl_run_script
from support.vehicle_probe import Vehicle

from plant.link import free_local_port

_PX4_BOOT_S = 90.0  # PX4 says "Ready for takeoff!" after ~15 s; a loaded machine takes longer


def _stop(process: subprocess.Popen[bytes]) -> None:
    if process.poll() is None:
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(timeout=15.0)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


@pytest.fixture(scope="module")
def fcplant_vehicle(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Vehicle]:
    send_port, bind_port = free_local_port(), free_local_port()
    log = tmp_path_factory.mktemp("fcplant") / "console.log"
    with log.open("wb") as console:
        process = subprocess.Popen(
            [sys.executable, "-m", "plant", "--fidelity", "px4", "--api", f"127.0.0.1:{send_port}",
             "--api-bind", f"127.0.0.1:{bind_port}", "--no-gcs"],
            stdout=console, stderr=subprocess.STDOUT)
    try:
        vehicle = Vehicle(f"127.0.0.1:{bind_port}")
        try:
            vehicle.heartbeat(timeout=60.0)
            yield vehicle
        finally:
            vehicle.close()
    finally:
        _stop(process)


@pytest.fixture(scope="module")
def px4_vehicle(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Vehicle]:
    run = str(sitl_run_script("FCS_PX4_SITL"))
    instance = int(os.environ.get("FCS_PX4_INSTANCE", "0"))
    workdir = tmp_path_factory.mktemp("px4")
    log = workdir / "console.log"
    env = {key: value for key, value in os.environ.items() if key != "PX4_SIM_SPEED_FACTOR"}  # real time
    with log.open("wb") as console:
        script = runnable_sitl(Path(run), workdir)
        process = subprocess.Popen([str(script), str(workdir / "vehicle"), str(instance)], stdout=console,
                                   stderr=subprocess.STDOUT, env=env)
    try:
        deadline = time.monotonic() + _PX4_BOOT_S
        while b"Ready for takeoff" not in log.read_bytes():
            if process.poll() is not None or time.monotonic() > deadline:
                tail = log.read_bytes()[-2000:].decode("utf-8", "replace")
                pytest.fail(f"PX4 SITL did not get ready (exit {process.poll()}); console:\n{tail}")
            time.sleep(0.5)
        vehicle = Vehicle(f"127.0.0.1:{14580 + instance}")
        try:
            vehicle.heartbeat(timeout=30.0)
            yield vehicle
        finally:
            vehicle.close()
    finally:
        _stop(process)


@pytest.fixture(scope="module", params=["fcplant", "px4"])
def vehicle(request: pytest.FixtureRequest) -> Vehicle:
    """Each conformance test runs on both vehicles; ``vehicle.name`` says which."""
    found: Vehicle = request.getfixturevalue(f"{request.param}_vehicle")
    found.name = request.param
    return found


# ---------------------------------------------------------------------------- ArduCopter

_ARDUPILOT_BOOT_S = 60.0   # HEARTBEAT ~1 s after start; a loaded machine takes longer
FCPLANT_EKF_READY_S = 12.0  # fcplant's EKF readiness, shortened from the SITL's 29 s to spare CI time


@pytest.fixture(scope="module")
def fcplant_copter(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Vehicle]:
    """fcplant --autopilot ardupilot, sending to a port the client listens on, as ArduPilot SITL does."""
    port = free_local_port()
    log = tmp_path_factory.mktemp("fcplant-copter") / "console.log"
    vehicle = Vehicle(f"udpin:127.0.0.1:{port}")
    with log.open("wb") as console:
        process = subprocess.Popen(
            [sys.executable, "-m", "plant", "--autopilot", "ardupilot", "--api", f"127.0.0.1:{port}",
             "--api-bind", "127.0.0.1:0"], stdout=console, stderr=subprocess.STDOUT)
    try:
        try:
            vehicle.heartbeat(timeout=60.0)
            vehicle.set_param("SIM_EKF_READY_S", FCPLANT_EKF_READY_S, mavlink.MAV_PARAM_TYPE_REAL32)
            yield vehicle
        finally:
            vehicle.close()
    finally:
        _stop(process)


@pytest.fixture(scope="module")
def ardupilot_sitl(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Vehicle]:
    """Real ArduCopter SITL from its defaults (WIPE=1), instance ``FCS_ARDUPILOT_INSTANCE`` (default 1)."""
    run = str(sitl_run_script("FCS_ARDUPILOT_SITL"))
    instance = int(os.environ.get("FCS_ARDUPILOT_INSTANCE", "1"))
    port = free_local_port()
    workdir = tmp_path_factory.mktemp("ardupilot")
    vehicle = Vehicle(f"udpin:127.0.0.1:{port}")
    env = {**os.environ, "WIPE": "1", "SPEEDUP": "1"}
    env.pop("EXTRA_DEFAULTS", None)   # ArduCopter's own defaults: the suite sets what it needs
    with (workdir / "console.log").open("wb") as console:
        process = subprocess.Popen([run, str(workdir / "vehicle"), str(instance), str(port)], stdout=console,
                                   stderr=subprocess.STDOUT, env=env)
    try:
        try:
            vehicle.heartbeat(timeout=_ARDUPILOT_BOOT_S)
            yield vehicle
        finally:
            vehicle.close()
    finally:
        _stop(process)


@pytest.fixture(scope="module", params=["fcplant", "ardupilot"])
def copter(request: pytest.FixtureRequest) -> Vehicle:
    """Each ArduCopter conformance test runs on fcplant-as-ArduCopter and on the SITL."""
    found: Vehicle = request.getfixturevalue("fcplant_copter" if request.param == "fcplant" else "ardupilot_sitl")
    found.name = request.param
    return found
