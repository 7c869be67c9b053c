"""`fcservice demo` as a newcomer runs it: one command, a run folder, exit 0."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytestmark = pytest.mark.e2e


def test_demo_flies_switches_law_and_writes_the_run_folder(tmp_path):
    done = subprocess.run([sys.executable, "-m", "fcservice", "demo", "--out", str(tmp_path), "--duration", "6"],
                          capture_output=True, text=True, timeout=400, cwd=tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr
    (folder,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    for name in ("flight.tlog", "metrics.json", "report.md", "run.json", "responses.png", "controls.png"):
        assert (folder / name).is_file(), name
    metrics = json.loads((folder / "metrics.json").read_text())
    for key in ("rmse_position", "rmse_rotation", "maxae_position", "maxae_rotation", "rmse_position_euclidean",
                "rmse_x", "rmse_yaw", "maxae_z"):
        assert isinstance(metrics[key], float), key
    assert metrics["scenario"] == "iv-eight"
    assert metrics["laws"] == ["nnfobc", "fobc"]  # switched half way by the ground station
    assert str(folder) in done.stdout and "rmse_position" in done.stdout


@pytest.mark.parametrize("args, message", [
    (["--law", "nope"], "unknown law"),
    (["--scenario", "nope"], "unknown scenario"),
    (["--mqtt", "ftp://x"], "MQTT broker"),
])
def test_demo_bad_input_is_one_line_and_exit_2(tmp_path, args, message):
    done = subprocess.run([sys.executable, "-m", "fcservice", "demo", "--out", str(tmp_path), *args],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and message in done.stderr
    assert not any(tmp_path.iterdir())


def test_demo_with_a_signing_key_signs_all_three_and_still_switches_law(tmp_path):
    key = tmp_path / "signing.key"
    key.write_text(bytes(range(32)).hex())
    out = tmp_path / "runs"
    done = subprocess.run([sys.executable, "-m", "fcservice", "demo", "--out", str(out), "--duration", "4",
                           "--signing-key", str(key)], capture_output=True, text=True, timeout=400, cwd=tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr
    (folder,) = [p for p in out.iterdir() if p.is_dir()]
    run = json.loads((folder / "run.json").read_text())
    assert run["signing"] and run["link"]["rx_unsigned"] == run["link"]["rx_bad_signature"] == 0
    assert "MAVLink 2 signing: on" in (folder / "plant.log").read_text()
    assert json.loads((folder / "metrics.json").read_text())["laws"] == ["nnfobc", "fobc"]  # a signed PARAM_SET


def test_demo_bad_signing_key_is_one_line_and_exit_2(tmp_path):
    done = subprocess.run([sys.executable, "-m", "fcservice", "demo", "--out", str(tmp_path / "runs"),
                           "--signing-key", str(tmp_path / "missing.key")], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "signing key" in done.stderr
    assert not (tmp_path / "runs").exists()
