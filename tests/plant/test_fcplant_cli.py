"""fcplant: every option documented, bad options one line and exit 2, and it really runs."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from dataclasses import replace

import pytest
from pymavlink.dialects.v20 import common as mavlink

from plant.cli import build_parser, config_from_args, main

OPTIONS = ["--lockstep", "--api", "--api-bind", "--gcs", "--gcs-bind", "--no-gcs", "--scenario", "--model",
           "--rig", "--rate", "--dt", "--lockstep-wait", "--no-disturbances", "--tlog", "--attitude-bandwidth"]


def test_help_documents_every_option(capsys) -> None:
    with pytest.raises(SystemExit) as info:
        main(["--help"])
    assert info.value.code == 0
    text = capsys.readouterr().out
    for option in OPTIONS:
        assert option in text
    for word in ("newton-euler", "thesis", "free", "gimbal", "14540", "14550", "iv-hover"):
        assert word in text


@pytest.mark.parametrize(
    "argv",
    [["--bogus"], ["--model", "rk45"], ["--rig", "tripod"], ["--rate"], ["--rate", "fast"],
     ["--api", "127.0.0.1"], ["--gcs-bind", "host:port"], ["--dt", "0.5"], ["--rate", "0"],
     ["--scenario", "no-such-scenario", "--api-bind", "127.0.0.1:0", "--no-gcs"],
     ["--attitude-bandwidth", "0"], ["--attitude-bandwidth", "nan"], ["--attitude-bandwidth", "fast"]],
)
def test_a_bad_option_is_one_line_and_exit_2(argv, capsys) -> None:
    try:
        code = main(argv)
    except SystemExit as exit_:
        code = exit_.code
    assert code == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fcplant: error:")
    assert "Traceback" not in captured.err + captured.out


def test_defaults_are_the_px4_sitl_ports() -> None:
    config = config_from_args(build_parser().parse_args([]))
    assert config.api == "udpout:127.0.0.1:14540?bind=0.0.0.0:14580"
    assert config.gcs == "udpout:127.0.0.1:14550?bind=0.0.0.0:18570"
    assert not config.lockstep and config.rate_hz == 250.0 and config.dt == 1e-3
    docker = config_from_args(build_parser().parse_args(["--api", "service:14540", "--gcs", "udpin:0.0.0.0:14550"]))
    assert docker.api == "udpout:service:14540?bind=0.0.0.0:14580"
    assert docker.gcs == "udpin:0.0.0.0:14550"


def test_the_attitude_bandwidth_places_the_plants_loop_for_its_motor() -> None:
    """--attitude-bandwidth: the inner loop `with_bandwidth` for the vehicle's motor lag, its attitude
    P read back as MC_ROLL_P/MC_PITCH_P; without it PX4's defaults."""
    from plant.autopilot.attitude_loop import AttitudeLoopGains
    from plant.autopilot.server import PlantServer

    placed = PlantServer(replace(config_from_args(build_parser().parse_args(["--attitude-bandwidth", "15"])),
                                 api=None, gcs=None))
    motor_lag = placed.core.simulator.params.motor_time_constant
    assert placed.core.gains == AttitudeLoopGains().with_bandwidth(15.0, motor_lag)
    assert placed.values["MC_ROLL_P"] == placed.values["MC_PITCH_P"] == placed.core.gains.attitude_p[0]
    assert PlantServer(replace(config_from_args(build_parser().parse_args([])), api=None, gcs=None)).core.gains == (
        AttitudeLoopGains())


START_UP_S = 120.0


@pytest.mark.realtime
def test_fcplant_runs_and_sends_heartbeats_where_told() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as listener:
        listener.bind(("127.0.0.1", 0))
        # the first HEARTBEAT comes once the plant has loaded its kernels: seconds, more on a
        # loaded machine (11.8 s seen beside a CPU hog), so the bound is for a plant that never
        # starts, not a start-up time
        listener.settimeout(START_UP_S)
        port = listener.getsockname()[1]
        process = subprocess.Popen(
            [sys.executable, "-m", "plant", "--api", f"127.0.0.1:{port}", "--api-bind", "127.0.0.1:0",
             "--no-gcs", "--lockstep"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            parser = mavlink.MAVLink(None)
            heartbeat = None
            deadline = time.monotonic() + START_UP_S
            while heartbeat is None and time.monotonic() < deadline:
                data, _ = listener.recvfrom(4096)
                for msg in parser.parse_buffer(data) or []:
                    if msg.get_type() == "HEARTBEAT":
                        heartbeat = msg
            assert heartbeat is not None
            assert heartbeat.autopilot == mavlink.MAV_AUTOPILOT_PX4 and heartbeat.type == mavlink.MAV_TYPE_QUADROTOR
            assert heartbeat.get_srcSystem() == 1 and heartbeat.get_srcComponent() == 1
        finally:
            process.terminate()
            out, err = process.communicate(timeout=10)
        assert "lockstep" in out and f"udpin://0.0.0.0:{port}" in out
        assert "Traceback" not in err
        assert process.returncode == 0  # SIGTERM (docker stop) is a clean shutdown
