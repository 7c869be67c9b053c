"""`fcservice run` refuses bad input with one line and exit code 2, before touching a socket."""

from __future__ import annotations

import pytest

from fcservice.cli import main


@pytest.mark.parametrize("args, message", [
    (["--law", "lqr"], "unknown law 'lqr'"),
    (["--scenario", "iv-square"], "unknown scenario 'iv-square'"),
    (["--vehicle", "serial:/dev/ttyS0"], "unknown scheme"),
    (["--vehicle", "udpin:localhost:99999"], "outside 0..65535"),
    (["--mqtt", "mqtt://"], "MQTT broker"),
    (["--duration", "-1", "--scenario", "iv-hover"], "--duration must be > 0"),
    (["--baseline", "autopilot", "--law", "pid"], "--baseline autopilot: the autopilot flies the reference; --law"),
    (["--baseline", "autopilot", "--scenario", "iii-step"], "iii-step is flown on the attitude rig"),
])
def test_bad_input_is_one_line_exit_2(capsys, tmp_path, args, message):
    assert main(["run", "--out", str(tmp_path), *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err
    assert not any(tmp_path.iterdir())


def test_bad_parameter_file_is_one_line_exit_2(capsys, tmp_path):
    params = tmp_path / "params.json"
    params.write_text('{"FC_CTRL": 12}')
    assert main(["run", "--out", str(tmp_path / "runs"), "--params", str(params)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "FC_CTRL=12 out of range" in err


def test_no_vehicle_within_the_connect_timeout_exits_non_zero_with_the_reason(capsys, tmp_path):
    # GIVEN nothing on the port; WHEN the service waits 2 s for a heartbeat
    code = main(["run", "--vehicle", "udpin:127.0.0.1:0", "--hold", "--connect-timeout", "2",
                 "--out", str(tmp_path)])
    out, err = capsys.readouterr()
    # THEN it said what it waited for, gave up with the reason, and left no run folder
    assert code == 1
    assert "waiting for the vehicle's heartbeat on udpin:127.0.0.1:0 (1 s)" in out
    assert "no heartbeat from the vehicle on udpin:127.0.0.1:0 within 2 s (--connect-timeout)" in out
    assert "nothing was flown" in err and not any(tmp_path.iterdir())


def test_a_port_in_use_is_one_line_exit_2_and_leaves_no_tlog(capsys, tmp_path):
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        code = main(["run", "--vehicle", f"udpin:127.0.0.1:{port}", "--hold", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "cannot bind" in err
    assert not any(tmp_path.iterdir())


def test_a_negative_connect_timeout_is_one_line_exit_2(capsys, tmp_path):
    assert main(["run", "--connect-timeout", "-1", "--out", str(tmp_path)]) == 2
    assert "--connect-timeout must be >= 0" in capsys.readouterr().err
