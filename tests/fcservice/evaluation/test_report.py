"""`write_report` and `fcservice report` on hand-made flights."""

import json
import math

import numpy as np
import pytest

from fcservice.cli import main
from fcservice.evaluation.report import (
    load_flight_log,
    save_flight_log,
    thesis_cell_problems,
    thesis_cells,
    write_report,
)
from fcservice.flightlog import FlightLog


def _flight(n=500, rig=False):
    t = np.arange(n) * 0.004
    y_ref = np.zeros((n, 6))
    y_ref[:, 2] = 2.5
    y = y_ref + 0.01 * np.sin(t)[:, None]
    u = np.full((n, 6), 0.1)
    if rig:
        y_ref[:, :3] = np.nan
        u[:, :3] = np.nan
    return FlightLog(t=t, y=y, y_ref=y_ref, u=u, law=np.full(n, 4), clipped=np.zeros(n, bool),
                     compute_time=np.full(n, 2e-4),
                     meta={"scenario": "iv-hover", "laws": ["nnfobc"], "output": "attitude",
                           "preset": "tuned", "rate_hz": 250.0})


def test_write_report_writes_metrics_figures_and_the_thesis_cells(tmp_path):
    report = write_report(tmp_path, _flight(), params={"scenario": "iv-hover", "law": "nnfobc",
                                                         "seed": 7})
    assert report == tmp_path / "report.md"
    for name in ("metrics.json", "responses.png", "controls.png", "trajectory.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["rmse_z"] == pytest.approx(math.sqrt(np.mean((0.01 * np.sin(np.arange(500) * 0.004)) ** 2)))
    text = report.read_text()
    assert "| seed | 7 |" in text
    assert "Table IV.2" in text and "0.0164" in text  # NNFOBC case 1 MaxAE position
    assert "thesis cell inconsistent: RMSE position 0.081 > MaxAE position 0.0164" in text


def test_rig_flight_has_no_3d_trajectory_and_null_position_metrics(tmp_path):
    write_report(tmp_path, _flight(rig=True), params={"scenario": "iii-step", "law": "sosmc"})
    assert not (tmp_path / "trajectory.png").exists()
    assert json.loads((tmp_path / "metrics.json").read_text())["rmse_position"] is None


def test_thesis_cells_and_their_inconsistencies():
    assert thesis_cells("iv-circle", "fobc")["rmse_rotation"] == 0.20
    assert thesis_cells("iv-ramp", "bc") == {}
    assert thesis_cells(None, "bc") == {}
    problems = thesis_cell_problems(thesis_cells("iv-circle", "fobc"))
    assert len(problems) == 1 and "rotation" in problems[0]


def test_flight_log_round_trips_through_npz(tmp_path):
    log = _flight()
    back = load_flight_log(save_flight_log(tmp_path / "flight.npz", log))
    np.testing.assert_array_equal(back.y, log.y)
    assert back.meta == log.meta


def test_report_command_on_run_folders_compares_them(tmp_path, capsys):
    for name in ("a", "b"):
        save_flight_log(tmp_path / name / "flight.npz", _flight())
    assert main(["report", str(tmp_path / "a"), str(tmp_path / "b")]) == 0
    out = capsys.readouterr().out
    assert "| run |" in out and (tmp_path / "a" / "report.md").is_file()


def test_report_command_on_a_missing_run_is_a_user_error(tmp_path, capsys):
    assert main(["report", str(tmp_path / "nothing")]) == 2
    assert "not a run folder" in capsys.readouterr().err


def test_report_command_reads_a_tlog_of_the_service(tmp_path, capsys):
    # GIVEN a tlog holding FCMETA and FCTICK records, as the service writes them
    from pymavlink.dialects.v20 import common as mavlink

    from fcservice.evaluation.metrics import compute_metrics
    from fcservice.flightlog import TickSample, encode_meta, encode_tick
    from plant.link import TlogWriter
    from plant.scenario import scenario_index

    log = _flight(n=300)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    path = tmp_path / "flight.tlog"
    with TlogWriter(path) as tlog:
        tlog.write(encode_meta(mav, scenario_index("iv-hover"), 0, 1, 250.0).pack(mav))
        for k in range(len(log)):
            msg = encode_tick(mav, TickSample(log.t[k], 4, log.y[k], log.y_ref[k], log.u[k], False, 2e-4))
            tlog.write(msg.pack(mav))
    # WHEN it is reported
    assert main(["report", str(path), "--json"]) == 0
    # THEN the metrics are those of the flight (to float32 precision) and a report is written
    reported = json.loads(capsys.readouterr().out)[str(path)]
    expected = compute_metrics(log)
    assert reported["rmse_z"] == pytest.approx(expected["rmse_z"], rel=1e-5)
    assert reported["samples"] == 300
    text = (tmp_path / "flight" / "report.md").read_text()
    assert "iv-hover" in text and "nnfobc" in text


def test_maxae_floor_comes_from_the_initial_error_and_the_reference_jumps(tmp_path):
    from fcservice.evaluation.report import maxae_floor
    from plant.scenario import load_scenario

    # iv-eight: z from 2 m to 4 m and ψ from 0 to 0.5 rad at t = 0
    assert maxae_floor(load_scenario("iv-eight")) == pytest.approx(
        {"maxae_position": 2.0, "maxae_rotation": 0.5})
    # a scenario that starts on its reference and has one 1 m jump: half of it
    path = tmp_path / "jump.toml"
    path.write_text('rig = "free"\nduration = 20.0\n[initial]\nposition = [0.0, 0.0, 1.0]\n'
                    '[reference]\nz = 1.0\nx = { kind = "constant", value = 1.0, t_from = 10.0 }\n')
    assert maxae_floor(load_scenario(str(path)))["maxae_position"] == pytest.approx(0.5)
    problems = thesis_cell_problems({"maxae_position": 0.1167}, load_scenario("iv-eight"))
    assert len(problems) == 1 and "below 2" in problems[0]
