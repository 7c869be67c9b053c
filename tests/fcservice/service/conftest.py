"""Real processes on real sockets: a lockstep `fcplant` and `fcservice run`, on free ports."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from fcservice.demo import plant_command
from plant.catalogue import TORQUE_EXTENSION
from plant.estimator import EstimatorParams
from plant.link import free_local_port

#: The vehicle time between two states of a default fcplant (PX4-faithful: one per estimator
#: cycle, 8 ms; lockstep answers each setpoint with the next one).
STATE_PERIOD = EstimatorParams().output_period_s
#: fcplant's torque extension (not PX4): torque setpoints and MAV_CMD_USER_1 (scenario disturbances).
TORQUE = ("--extension", TORQUE_EXTENSION)
#: ODOMETRY as the exact state instead of the estimator model's (PX4-like drifting errors).
TRUE_STATE = ("--estimator", "truth")


@dataclass
class Plant:
    api_port: int
    gcs_port: int
    scenario: str
    log: Path
    options: tuple[str, ...] = ()  # more fcplant options, e.g. TORQUE ("not PX4") or TRUE_STATE
    process: subprocess.Popen | None = None

    def start(self) -> None:
        self.process = subprocess.Popen(plant_command(self.api_port, self.gcs_port, self.scenario, 250)
                                        + list(self.options),
                                        stdout=self.log.open("ab"), stderr=subprocess.STDOUT)

    def kill(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGKILL)
            self.process.wait(10)


@pytest.fixture
def plant_factory(tmp_path: Path) -> Iterator:
    plants: list[Plant] = []

    def start(scenario: str, options: tuple[str, ...] = ()) -> Plant:
        plant = Plant(free_local_port(), free_local_port(), scenario, tmp_path / f"plant{len(plants)}.log",
                      options)
        plant.start()
        plants.append(plant)
        return plant

    yield start
    for plant in plants:
        plant.kill()


def service_command(plant: Plant, out: Path, *args: str) -> list[str]:
    return [sys.executable, "-m", "fcservice", "run", "--vehicle", f"udpin:127.0.0.1:{plant.api_port}",
            "--out", str(out), *args]


def start_service(plant: Plant, out: Path, *args: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(service_command(plant, out, *args), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=env)


def run_folder_of(out: Path) -> Path:
    (folder,) = [p for p in out.iterdir() if p.is_dir()]
    return folder


def run_summary(folder: Path) -> dict:
    return json.loads((folder / "run.json").read_text())


def assert_steady_ticks(t, period: float = STATE_PERIOD) -> None:
    """One control step per state period of scenario time (lockstep: simulation time), allowing the
    few states a heavily loaded machine makes the loop skip (it flies the freshest state), but
    no gap that a blocked loop would leave (the plant then runs on in real time)."""
    periods = np.diff(t)
    assert np.mean(np.abs(periods - period) < 1e-5) >= 0.97, periods[np.abs(periods - period) >= 1e-5]
    assert periods.max() < 0.5
