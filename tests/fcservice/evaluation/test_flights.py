"""`fcservice flights`: its pure pieces (who landed, ratios, the table) and its command line.

The flights themselves are real `fcservice run` processes against real vehicles: the end-to-end
test flies one against fcplant (`test_a_short_table_against_fcplant`).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from pathlib import Path

import pytest

from fcservice.cli import main
from fcservice.evaluation.flights import (
    Flight,
    FlightResult,
    clock_lines,
    format_table,
    landed_by,
    read_result,
    with_ratios,
)


def _result(vehicle: str, scenario: str, controller: str, rmse: float, code: int = 0) -> FlightResult:
    return FlightResult(
        vehicle,
        scenario,
        controller,
        code,
        "landed",
        "service",
        rmse,
        rmse / 2,
        rmse / 3,
        rmse / 3,
        rmse / 3,
        125.0,
        80.0,
        "",
    )


def test_who_landed_comes_from_run_json() -> None:
    ours = {"result": "landed", "flown": True, "events": [{"event": "touchdown"}, {"event": "disarmed"}]}
    handed = {
        "result": "aborted: the vehicle did not report landed within 15 s; landing handed to the "
        "autopilot, the autopilot disarmed",
        "flown": True,
        "events": [],
    }
    stuck = {
        "result": "aborted: disarming refused 10 times; landing handed to the autopilot, still armed after 60 s",
        "flown": True,
        "events": [],
    }
    refused = {"result": "refused: torque output ...", "flown": False, "events": []}
    # the vehicle's failsafe landed it in the take-off; the service's disarm at the end proves nothing
    failsafe = {
        "result": "landed",
        "flown": True,
        "events": [{"event": "vehicle: Failsafe: offboard lost, switching to Return"}, {"event": "disarmed"}],
    }
    assert [landed_by(r) for r in (failsafe, ours, handed, stuck, refused, None)] == [
        "autopilot (Failsafe: offboard lost, switching to Return)",
        "service",
        "autopilot (NAV_LAND)",
        "nobody: still armed",
        "not flown",
        "no run folder",
    ]


def test_ratios_are_to_the_baseline_on_the_same_vehicle_and_to_the_other_vehicle() -> None:
    results = with_ratios(
        [
            _result("px4-sitl", "iv-hover", "pid", 0.6),
            _result("px4-sitl", "iv-hover", "autopilot", 1.2),
            _result("fcplant", "iv-hover", "pid", 0.3),
            _result("fcplant", "iv-hover", "autopilot", 0.6),
            _result("fcplant", "iv-circle", "pid", 0.5),
        ]
    )
    by = {(r.vehicle, r.scenario, r.controller): r for r in results}
    assert by["px4-sitl", "iv-hover", "pid"].ratio_to_baseline == pytest.approx(0.5)
    assert by["px4-sitl", "iv-hover", "pid"].ratio_to_other_vehicle == pytest.approx(2.0)
    assert by["fcplant", "iv-hover", "pid"].ratio_to_other_vehicle == pytest.approx(0.5)
    assert math.isnan(by["px4-sitl", "iv-hover", "autopilot"].ratio_to_baseline)  # the baseline itself
    assert by["px4-sitl", "iv-hover", "autopilot"].ratio_to_other_vehicle == pytest.approx(2.0)
    circle = by["fcplant", "iv-circle", "pid"]  # no baseline, no other vehicle flew it
    assert math.isnan(circle.ratio_to_baseline) and math.isnan(circle.ratio_to_other_vehicle)
    table = format_table(results).splitlines()
    assert "px4-sitl ÷ fcplant" in table[0] and len(table) == 2 + 3
    assert table[2].startswith("| iv-hover | pid | 0 | service | 0.600 | 0.300 | 0.50 | 0 | service | 0.300 |")
    assert table[2].endswith("| 2.00 |") and "| — |" in table[4]


def test_the_vehicle_clock_is_measured_from_run_json_and_each_vehicle_gets_its_ranges(tmp_path: Path) -> None:
    # GIVEN a recorded flight whose loop ticked 61 times per wall second and 122 per vehicle second
    flight = Flight("px4-sitl", "iv-hover", "pid")
    run_dir = tmp_path / "px4-sitl" / "iv-hover" / "pid" / "runs" / "r1"
    run_dir.mkdir(parents=True)
    (run_dir.parent.parent / "flight.json").write_text(json.dumps({"exit_code": 0, "wall_s": 99.0, "why": ""}))
    run = {"result": "landed", "flown": True, "events": [], "state_rate_hz": 122.0, "timing": {"wall_rate_hz": 61.0}}
    (run_dir / "run.json").write_text(json.dumps(run))
    # THEN PX4 ran at half speed, and that is what the clock lines say beside the state rate
    result = read_result(tmp_path, flight)
    assert result is not None and result.vehicle_speed == pytest.approx(0.5)
    slower = dataclasses.replace(result, state_rate_hz=111.4, vehicle_speed=0.25)
    unknown = dataclasses.replace(_result("fcplant", "iv-hover", "pid", 0.3), state_rate_hz=math.nan)
    assert clock_lines([result, slower, unknown]).splitlines() == [
        "px4-sitl: 2 flights; states 111–122 Hz of vehicle time, vehicle clock 0.25–0.50× the wall clock",
        "fcplant: 1 flights; states — Hz of vehicle time, vehicle clock —× the wall clock",
    ]


@pytest.mark.parametrize(
    "args, message",
    [
        (["--laws", "pid,lqr"], "--laws 'pid,lqr': unknown lqr"),
        (["--scenarios", "iii-step"], "iii-step is flown on the attitude rig"),
        (["--scenarios", "iv-square"], "unknown scenario 'iv-square'"),
        (["--vehicles", "px4-sitl"], "needs --px4-sitl RUN"),
        (["--px4-sitl", "/no/such/run"], "--px4-sitl /no/such/run: no such file"),
        (["--vehicles", "ardupilot"], "--vehicles 'ardupilot': unknown ardupilot"),
        (["--duration", "0"], "--duration must be > 0"),
        (["--px4-sitl", "/bin/sh", "--vehicles", "px4-sitl", "--px4-speed-factor", "0"], "must be > 0, got 0.0"),
        (["--laws", "none", "--no-baseline"], "nothing to fly"),
        (["--read-only", "--again"], "--read-only and --again"),
    ],
)
def test_bad_input_is_one_line_exit_2(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, args: list[str], message: str
) -> None:
    assert main(["flights", "--out", str(tmp_path / "table"), *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "table").exists()


@pytest.mark.e2e
def test_a_short_table_against_fcplant(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # GIVEN the baseline alone, 3 s of iv-hover against fcplant (PX4 fidelity, lockstep): fcplant's
    # own position controller follows the position targets in OFFBOARD (a law's flight through
    # `fcservice run` is tested in tests/fcservice/service)
    args = [
        "flights",
        "--vehicles",
        "fcplant",
        "--laws",
        "none",
        "--scenarios",
        "iv-hover",
        "--duration",
        "3",
        "--out",
        str(tmp_path),
    ]
    assert main(args) == 0
    out, err = capsys.readouterr()
    # THEN a progress line for the flight, the table on stdout, the same in table.md, one CSV row
    assert "[1/1] fcplant iv-hover autopilot: exit 0, landed by service, RMSE Σ" in err
    assert out == (tmp_path / "table.md").read_text() and "| iv-hover | autopilot | 0 | service |" in out
    assert out.startswith("fcplant: 1 flights; states ") and "× the wall clock\n\n| scenario" in out
    (row,) = csv.DictReader((tmp_path / "flights.csv").open())
    assert row["exit_code"] == "0" and float(row["rmse_position"]) > 0
    run = json.loads((Path(row["run_dir"]) / "run.json").read_text())
    assert run["baseline"] == "autopilot" and run["result"] == "landed"
    assert "autopilot" in (Path(row["run_dir"]) / "report.md").read_text()
    # WHEN asked again, the flight is read back, not flown again
    assert main(args) == 0
    assert "(already flown)" in capsys.readouterr().err
