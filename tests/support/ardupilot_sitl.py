"""Starting the prebuilt ArduCopter SITL from a ``run`` script such as ``../shared/ardupilot-sitl/run``
(``FCS_ARDUPILOT_SITL``): a fresh parameter store, extra defaults written for the run, its own
instance and UDP port so it never meets another SITL on the machine.

The SITL exits by itself when the process that started it dies (it polls its parent's pid), so
the caller keeps the returned process's parent — itself — alive for the SITL's whole life.
"""

from __future__ import annotations

import os
import socket
import subprocess
from collections.abc import Mapping
from pathlib import Path

__all__ = ["free_udp_port", "start_ardupilot_sitl"]


def free_udp_port() -> int:
    """A UDP port nobody holds now (the SITL sends to it; the service listens there)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def start_ardupilot_sitl(
    run: Path, work: Path, instance: int, udp_port: int, defaults: Mapping[str, float]
) -> subprocess.Popen[bytes]:
    """The SITL of `run` as instance `instance` (its TCP and RC ports move with it), sending to
    127.0.0.1:`udp_port`, from ArduPilot's defaults plus `defaults` (a .parm file under `work`)."""
    work.mkdir(parents=True, exist_ok=True)
    parm = work / "extra.parm"
    parm.write_text("".join(f"{name} {value:g}\n" for name, value in defaults.items()))
    env = {**os.environ, "WIPE": "1", "EXTRA_DEFAULTS": str(parm)}
    with (work / "sitl.log").open("wb") as log:  # the SITL writes to its own copy of the descriptor
        return subprocess.Popen(
            [str(run), str(work / "vehicle"), str(instance), str(udp_port)],
            env=env,
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
