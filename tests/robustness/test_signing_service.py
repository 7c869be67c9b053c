"""MAVLink 2 signing on the service: ``fcservice run --signing-key FILE`` against a signing ``fcplant``.

Both are subprocesses; a ground station holding the key watches on the plant's GCS link. With
the key on both the flight goes as without; an intruder writing straight to the service's UDP
port (unsigned, with a wrong key, MAVLink 1, a replay) is refused and counted in its run.json.
"""

from __future__ import annotations

import asyncio
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from pymavlink.dialects.v20 import common as mavlink

from fcservice.service.cli import SIGNING_KEY_ENV
from fcservice.service.param_server import encode_int32
from plant.link import MavlinkLink, free_local_port
from support.processes import start_fcplant, start_service
from support.ground_station import KEY, OTHER_KEY, Sender, reassemble, signer

HOLDING = "holding; a ground station may send SET_POSITION_TARGET_LOCAL_NED"  # 64 characters: 2 chunks


@pytest.fixture
def key_file(tmp_path):
    path = tmp_path / "signing.key"
    path.write_text(KEY.hex() + "\n")
    return path


@pytest.mark.parametrize("content, message", [
    (None, "cannot read it"),
    ("ab" * 31, "expected 64 hexadecimal characters"),
    ("zz" * 32, "not hexadecimal"),
])
def test_a_bad_key_file_is_one_line_and_exit_2(tmp_path, content, message) -> None:
    path = tmp_path / "signing.key"
    if content is not None:
        path.write_text(content)
    done = subprocess.run([sys.executable, "-m", "fcservice", "run", "--hold", "--out", str(tmp_path / "runs"),
                           "--signing-key", str(path)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and message in done.stderr, done.stderr
    assert not (tmp_path / "runs").exists()


def fc_ctrl_set(codec: mavlink.MAVLink, force_mavlink1: bool = False) -> bytes:
    """PARAM_SET FC_CTRL = 0 (PID) for the service: what an intruder would like it to obey."""
    return codec.param_set_encode(1, 191, b"FC_CTRL", encode_int32(0, "bytewise"),
                                  mavlink.MAV_PARAM_TYPE_INT32).pack(codec, force_mavlink1=force_mavlink1)


@pytest.mark.realtime
async def test_signed_service_and_plant_fly_and_the_service_refuses_what_is_not_signed(tmp_path, key_file) -> None:
    service_port, bind_port = free_local_port(), free_local_port()
    async with await MavlinkLink.open("udpin:127.0.0.1:0", system=255, component=190, signing_key=KEY) as gcs:
        service = start_service(service_port, tmp_path, "--signing-key", str(key_file))
        plant = start_fcplant(service_port, bind_port, gcs.local_address[1], key_file=key_file)
        intruder = Sender(("127.0.0.1", service_port))
        try:
            texts: list = []
            async with asyncio.timeout(90.0):
                async for rx in gcs.messages():  # the service's STATUSTEXTs, forwarded by the plant
                    if rx.msg.get_type() == "STATUSTEXT" and rx.msg.get_srcComponent() == 191:
                        texts.append(rx.msg)
                        if HOLDING in reassemble(texts):
                            break
            unsigned = signer(None)
            read = signer(KEY).param_request_read_encode(1, 191, b"FC_CTRL", -1).pack(signer(KEY))
            intruder.send(
                fc_ctrl_set(unsigned),
                unsigned.command_long_encode(1, 191, mavlink.MAV_CMD_USER_1, 0, 0, 0, 0, 0, 0, 0, 0).pack(unsigned),
                fc_ctrl_set(signer(OTHER_KEY)),
                fc_ctrl_set(unsigned, force_mavlink1=True),
                read, read)  # the second is a replay
            await asyncio.sleep(1.0)
            assert service.poll() is None and plant.poll() is None
            service.send_signal(signal.SIGTERM)
            _, err = service.communicate(timeout=60)
            assert service.returncode == 0 and "Traceback" not in err, err
            (folder,) = [path.parent for path in tmp_path.glob("*/run.json")]
            run = json.loads((folder / "run.json").read_text())
            assert run["signing"] and run["result"] == "stopped"
            link = run["link"]
            assert link["rx_unsigned"] >= 2 and link["rx_bad_signature"] >= 1, link
            assert link["rx_mavlink1"] >= 1 and link["rx_replayed"] >= 1, link
            events = [event["event"] for event in run["events"]]
            assert "armed" in events and not any(e.startswith("parameters set") for e in events)
            assert json.loads((folder / "params.json").read_text())["FC_CTRL"] != 0
        finally:
            intruder.close()
            for process in (service, plant):
                if process.poll() is None:
                    process.kill()
                process.communicate()


DOCKER = Path(__file__).parents[2] / "docker"


def test_the_compose_signing_file_hands_both_containers_the_key_as_a_secret() -> None:
    base = yaml.safe_load((DOCKER / "compose.yaml").read_text())
    signing = yaml.safe_load((DOCKER / "compose.signing.yaml").read_text())
    assert set(signing["services"]) == {"plant", "fcservice"} <= set(base["services"])
    for service in signing["services"].values():
        assert service["environment"] == {SIGNING_KEY_ENV: "/run/secrets/mavlink_signing_key"}
        assert service["secrets"] == ["mavlink_signing_key"]
    assert "signing.key" in signing["secrets"]["mavlink_signing_key"]["file"]


@pytest.mark.parametrize("command", [["fcservice", "run", "--hold"], ["plant", "--no-gcs"]])
def test_the_key_file_can_come_from_the_environment(tmp_path, command) -> None:
    env = {**os.environ, SIGNING_KEY_ENV: str(tmp_path / "missing.key")}
    done = subprocess.run([sys.executable, "-m", *command], capture_output=True, text=True, timeout=60, env=env,
                          cwd=tmp_path)
    assert done.returncode == 2 and "missing.key" in done.stderr and done.stderr.count("\n") == 1, done.stderr


def test_with_the_key_from_the_environment_the_service_signs(tmp_path, key_file) -> None:
    env = {**os.environ, SIGNING_KEY_ENV: str(key_file)}
    service = subprocess.Popen([sys.executable, "-m", "fcservice", "run", "--vehicle", "udpin:127.0.0.1:0", "--hold",
                                "--out", str(tmp_path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env=env)
    try:
        assert "preparing the control laws" in service.stdout.readline()
        assert "MAVLink 2 signing on" in service.stdout.readline()
        service.send_signal(signal.SIGTERM)
        out, err = service.communicate(timeout=60)
    finally:
        if service.poll() is None:
            service.kill()
            service.communicate()
    # stopped before any vehicle was heard: a clean stop, but nothing was flown (exit 1, said)
    assert service.returncode == 1 and "nothing was flown" in out + err and "Traceback" not in err, out + err
