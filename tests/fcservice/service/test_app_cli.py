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
