"""Vehicles to fly against, started and stopped by the package: one interface, `Launcher`.

A launcher starts a vehicle (a process of its own), says when it is ready and which MAVLink URL
`fcservice run --vehicle` reaches it on, and stops it. Two exist:

- `PX4Sitl`: a real PX4 SITL from a ``run`` script such as ``../shared/px4-sitl/run`` (``run
  WORKDIR [INSTANCE]``; the API link sends to UDP 14540 + INSTANCE), ready when its console says
  ``Ready for takeoff``. Booting takes 15–20 s; ``fresh`` boots one per flight, else one PX4 is
  kept for several (each flight ends landed and disarmed, but the estimate's drift and a vehicle
  left tilted carry into the next one: docs/px4.md).
- `Fcplant`: ``fcplant --fidelity px4`` (PX4-faithful) on free local ports, fresh per flight
  (it boots in seconds), lockstep by default: one control period per setpoint, so a loaded
  machine slows the flight down instead of changing it (in real time on a machine at load 18
  on 2 cores its physics fell to 35–75 states/s and two laws diverged); real time on request.

- `ArduPilotSitl`: the prebuilt ArduCopter SITL from a ``run`` script such as
  ``../shared/ardupilot-sitl/run`` (``run WORKDIR INSTANCE UDP_PORT``; it sends to that UDP port),
  from ArduPilot's defaults (``WIPE=1``) plus the parameters given, at its ``SPEEDUP``. It needs no
  wait for readiness here: the service waits for its EKF. Kept for all its flights, as PX4 is. It
  exits by itself when the process that started it dies (it polls its parent's pid), so the
  launcher's process must live as long as the SITL.
- `Fcplant` with ``autopilot="ardupilot"``: fcplant as an ArduCopter (``--autopilot ardupilot``),
  kept for all its flights (its EKF readiness delay, as ArduCopter's, is paid once).

PX4 finds its modules as ``px4-<name>`` symbolic links beside its binary. A copy of the SITL
folder that lost those links keeps them as small text files, which its ``run`` script does not
repair (it only makes links that are missing), and PX4 then exits at boot with ``px4-param:
Permission denied``. `runnable_sitl` hands back a script that works either way: the original
when its links are links, otherwise a copy of it in a work folder beside links made there to
the original binary and ``etc``.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Protocol

from fcservice.errors import UserError
from plant.link import free_local_port

__all__ = [
    "Launcher",
    "LaunchError",
    "PX4Sitl",
    "Fcplant",
    "ArduPilotSitl",
    "runnable_sitl",
    "px4_sitl_script",
    "ardupilot_sitl_script",
    "PX4_READY",
]

PX4_READY = b"Ready for takeoff"
PX4_API_PORT = 14540  # PX4 SITL's API link sends to this port + its instance
_STOP_WAIT_S = 20.0


class LaunchError(RuntimeError):
    """The vehicle did not start (its console's last lines say why)."""


class Launcher(Protocol):
    """A vehicle the package starts and stops."""

    #: What the vehicle is, for tables and progress lines ("px4-sitl", "fcplant").
    name: str

    def start(self) -> str:
        """A vehicle ready to fly (started now, or the one kept from the last flight when it is
        reused); the URL of `fcservice run --vehicle` for it. LaunchError when it does not start."""

    def after_flight(self) -> None:
        """A flight is done: stop the vehicle unless it is kept for the next one."""

    def stop(self) -> None:
        """Stop the vehicle, if one runs."""


def runnable_sitl(run: Path, work: Path) -> Path:
    """A ``run`` script for ``run``'s SITL that boots, repaired under ``work`` when needed."""
    home = run.resolve().parent
    binary = home / "bin" / "px4"
    modules = [path for path in (home / "bin").glob("px4-*") if path.name != "px4-alias.sh"]
    if all(path.is_symlink() for path in modules):
        return run
    repaired = work / "px4-sitl"
    (repaired / "bin").mkdir(parents=True, exist_ok=True)
    for name in ["px4", *(path.name for path in modules)]:
        link = repaired / "bin" / name
        if not link.is_symlink():
            link.symlink_to(binary)
    shutil.copy(home / "bin" / "px4-alias.sh", repaired / "bin" / "px4-alias.sh")
    if not (repaired / "etc").exists():
        (repaired / "etc").symlink_to(home / "etc")
    script = repaired / "run"
    shutil.copy(run.resolve(), script)
    os.chmod(script, 0o755)
    return script


def px4_sitl_script(path: str | Path) -> Path:
    """A user's ``--px4-sitl RUN``, checked: UserError (one line) when it is no run script."""
    script = Path(path)
    if not script.is_file():
        raise UserError(f"--px4-sitl {path}: no such file (give a PX4 SITL run script, e.g. ../shared/px4-sitl/run)")
    if not os.access(script, os.X_OK):
        raise UserError(f"--px4-sitl {path}: not executable (a PX4 SITL run script: run WORKDIR [INSTANCE])")
    if not (script.resolve().parent / "bin" / "px4").is_file():
        raise UserError(f"--px4-sitl {path}: no bin/px4 beside it (a PX4 SITL folder has bin/px4 and etc/)")
    return script


def _stop_process(process: subprocess.Popen[bytes] | None) -> None:
    if process is None or process.poll() is not None:
        return
    process.send_signal(signal.SIGTERM)
    try:
        process.wait(timeout=_STOP_WAIT_S)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()


def _console_tail(log: Path, size: int = 2000) -> str:
    return log.read_bytes()[-size:].decode("utf-8", "replace") if log.is_file() else ""


class PX4Sitl:
    """A real PX4 SITL from its ``run`` script (module docstring).

    `work`: its folder (the vehicle's parameters and logs under ``vehicle-<k>``, the console in
    ``console-<pid>-<k>.log``, a repaired run script when needed). `speed_factor`: PX4_SIM_SPEED_FACTOR
    (None: real time, whatever the environment says).
    """

    name = "px4-sitl"

    def __init__(
        self,
        run: Path,
        work: Path,
        instance: int = 0,
        fresh: bool = False,
        speed_factor: float | None = None,
        boot_timeout: float = 120.0,
    ) -> None:
        self.run, self.work, self.instance, self.fresh = run, work, instance, fresh
        self.speed_factor, self.boot_timeout = speed_factor, boot_timeout
        self.boots = 0
        self._process: subprocess.Popen[bytes] | None = None

    @property
    def url(self) -> str:
        return f"udpin:127.0.0.1:{PX4_API_PORT + self.instance}"

    def start(self) -> str:
        if self._process is not None and self._process.poll() is None:
            return self.url
        self.boots += 1
        self.work.mkdir(parents=True, exist_ok=True)
        script = runnable_sitl(self.run, self.work)
        env = {key: value for key, value in os.environ.items() if key != "PX4_SIM_SPEED_FACTOR"}
        if self.speed_factor is not None:
            env["PX4_SIM_SPEED_FACTOR"] = f"{self.speed_factor:g}"
        log = self.work / f"console-{os.getpid()}-{self.boots}.log"  # several tables may share a folder
        with log.open("wb") as console:
            self._process = subprocess.Popen(
                [str(script), str(self.work / f"vehicle-{self.boots}"), str(self.instance)],
                stdout=console,
                stderr=subprocess.STDOUT,
                env=env,
                start_new_session=True,
            )
        deadline = time.monotonic() + self.boot_timeout
        while PX4_READY not in log.read_bytes():
            if self._process.poll() is not None or time.monotonic() > deadline:
                code = self._process.poll()
                self.stop()
                raise LaunchError(
                    f"PX4 SITL did not get ready within {self.boot_timeout:g} s (exit {code}); "
                    f"console {log}:\n{_console_tail(log)}"
                )
            time.sleep(0.5)
        return self.url

    def after_flight(self) -> None:
        if self.fresh:
            self.stop()

    def stop(self) -> None:
        _stop_process(self._process)
        self._process = None


class Fcplant:
    """``fcplant --fidelity px4`` on free local ports, a fresh one per flight (module docstring).

    No scenario is given to it, so it applies no disturbances (the flight PX4 SITL flies too).
    """

    name = "fcplant"

    def __init__(
        self,
        work: Path,
        lockstep: bool = True,
        rate_hz: int = 250,
        estimator_seed: int = 0,
        lockstep_wait: float = 10.0,
        autopilot: str = "px4",
    ) -> None:
        self.work, self.lockstep, self.rate_hz, self.estimator_seed = work, lockstep, rate_hz, estimator_seed
        #: "px4" (at PX4 fidelity, fresh per flight) or "ardupilot" (kept for all its flights)
        self.autopilot = autopilot
        #: wall s without setpoints before lockstep falls back to real time: longer than the service's
        #: stalls on a loaded machine (fcplant's 0.2 s let a load of 20 advance the vehicle 0.6 s unflown,
        #: 2 s let a load of 26 advance it through a 4 s stall: offboard lost in the take-off)
        self.lockstep_wait = lockstep_wait
        self.boots = 0
        self._process: subprocess.Popen[bytes] | None = None
        self._url = ""

    def start(self) -> str:
        if self._process is not None and self._process.poll() is None:
            return self._url
        self.boots += 1
        self.work.mkdir(parents=True, exist_ok=True)
        port = free_local_port()
        dialect = ["--fidelity", "px4"] if self.autopilot == "px4" else ["--autopilot", self.autopilot]
        command = [
            sys.executable,
            "-m",
            "plant",
            *dialect,
            "--api",
            f"127.0.0.1:{port}",
            "--api-bind",
            "127.0.0.1:0",
            "--no-gcs",
            "--rate",
            str(self.rate_hz),
            "--estimator-seed",
            str(self.estimator_seed),
        ]
        if self.lockstep:
            command += ["--lockstep", "--lockstep-wait", f"{self.lockstep_wait:g}"]
        log = self.work / f"console-{os.getpid()}-{self.boots}.log"  # several tables may share a folder
        with log.open("wb") as console:
            self._process = subprocess.Popen(command, stdout=console, stderr=subprocess.STDOUT, start_new_session=True)
        time.sleep(0.5)
        if self._process.poll() is not None:
            raise LaunchError(
                f"fcplant exited at start ({self._process.returncode}); console {log}:\n{_console_tail(log)}"
            )
        self._url = f"udpin:127.0.0.1:{port}"
        return self._url

    def after_flight(self) -> None:
        if self.autopilot == "px4":
            self.stop()

    def stop(self) -> None:
        _stop_process(self._process)
        self._process = None


def ardupilot_sitl_script(path: str | Path) -> Path:
    """A user's ``--ardupilot-sitl RUN``, checked: UserError (one line) when it is no run script."""
    script = Path(path)
    if not script.is_file():
        raise UserError(
            f"--ardupilot-sitl {path}: no such file (give an ArduCopter SITL run script, "
            "e.g. ../shared/ardupilot-sitl/run)"
        )
    if not os.access(script, os.X_OK):
        raise UserError(f"--ardupilot-sitl {path}: not executable (run WORKDIR INSTANCE UDP_PORT)")
    if not (script.resolve().parent / "bin" / "arducopter").is_file():
        raise UserError(f"--ardupilot-sitl {path}: no bin/arducopter beside it")
    return script


class ArduPilotSitl:
    """The prebuilt ArduCopter SITL from its ``run`` script (module docstring).

    `work`: its folder (``vehicle-<k>`` its parameter store and logs, ``extra-<k>.parm`` the
    parameters given, ``console-<pid>-<k>.log``). `params`: set on top of ArduPilot's defaults
    (e.g. ``ARMING_SKIPCHK -1``, ``GUID_OPTIONS 8``). `speedup`: its ``SPEEDUP`` (1: real time;
    below 1 its clock runs slower than the wall's, so a loaded machine keeps up with it).
    `udp_port` 0: a free one.
    """

    name = "ardupilot-sitl"

    def __init__(
        self,
        run: Path,
        work: Path,
        instance: int = 6,
        params: dict[str, float] | None = None,
        speedup: float = 1.0,
        udp_port: int = 0,
    ) -> None:
        self.run, self.work, self.instance = run, work, instance
        self.params, self.speedup, self.udp_port = dict(params or {}), speedup, udp_port
        self.boots = 0
        self._process: subprocess.Popen[bytes] | None = None
        self._port = 0

    @property
    def url(self) -> str:
        return f"udpin:127.0.0.1:{self._port}"

    @property
    def process(self) -> subprocess.Popen[bytes] | None:
        """The SITL's process (the ``run`` script exec's the binary: its pid is the SITL's)."""
        return self._process

    def start(self) -> str:
        if self._process is not None and self._process.poll() is None:
            return self.url
        self.boots += 1
        self.work.mkdir(parents=True, exist_ok=True)
        self._port = self.udp_port or free_local_port()
        parm = self.work / f"extra-{self.boots}.parm"
        parm.write_text("".join(f"{name} {value:g}\n" for name, value in self.params.items()))
        env = {**os.environ, "WIPE": "1", "EXTRA_DEFAULTS": str(parm), "SPEEDUP": f"{self.speedup:g}"}
        log = self.work / f"console-{os.getpid()}-{self.boots}.log"
        with log.open("wb") as console:  # the SITL writes to its own copy of the descriptor
            self._process = subprocess.Popen(
                [str(self.run), str(self.work / f"vehicle-{self.boots}"), str(self.instance), str(self._port)],
                stdout=console,
                stderr=subprocess.STDOUT,
                env=env,
                start_new_session=True,
            )
        time.sleep(1.0)
        if self._process.poll() is not None:
            raise LaunchError(
                f"ArduCopter SITL exited at start ({self._process.returncode}); console {log}:\n{_console_tail(log)}"
            )
        return self.url

    def after_flight(self) -> None:
        pass  # kept: each flight ends landed and disarmed by ArduCopter's LAND

    def stop(self) -> None:
        _stop_process(self._process)
        self._process = None
