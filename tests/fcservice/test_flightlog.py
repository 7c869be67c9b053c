"""The flight log round-trips through a real .tlog, and its recorder builds consistent arrays."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from fcservice.control.laws import law_id
from fcservice.flightlog import (
    FlightLog,
    FlightLogError,
    FlightLogRecorder,
    TickSample,
    encode_meta,
    encode_tick,
    flight_log_from_messages,
    read_flight_log,
)
from plant.link import TlogWriter
from plant.scenario import scenario_index


def _rows(n: int, rng: np.random.Generator) -> list[dict]:
    return [
        dict(t=0.004 * k, law=law_id("nnfobc") if k < n // 2 else law_id("pid"),
             y=rng.normal(size=6), y_ref=rng.normal(size=6),
             u=np.r_[rng.normal(size=5), np.nan], clipped=bool(k % 3 == 0),
             compute_time=1e-4 * k)
        for k in range(n)
    ]


def test_tlog_round_trip_keeps_every_column(tmp_path):
    # GIVEN ticks written into a .tlog as the service writes them, between other traffic
    rng = np.random.default_rng(1)
    rows = _rows(40, rng)
    mav = mavlink.MAVLink(None, 1, 191)
    path = tmp_path / "flight.tlog"
    with TlogWriter(path) as tlog:
        tlog.write(mav.heartbeat_encode(18, 8, 0, 0, 4).pack(mav))
        tlog.write(encode_meta(mav, scenario_index("iv-eight"), 1, 0, 250.0).pack(mav))
        for row in rows:
            tlog.write(encode_tick(mav, TickSample(**row)).pack(mav))
    # WHEN it is read back
    log = read_flight_log(path)
    # THEN every column survives (to float32) and the meta data names what was flown
    assert len(log) == 40
    np.testing.assert_allclose(log.t, [r["t"] for r in rows], atol=1e-6)
    np.testing.assert_allclose(log.y, [r["y"] for r in rows], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(log.y_ref, [r["y_ref"] for r in rows], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(log.u, [r["u"] for r in rows], rtol=1e-6, atol=1e-6)
    assert np.isnan(log.u[:, 5]).all()
    assert log.clipped.tolist() == [r["clipped"] for r in rows]
    assert log.law.tolist() == [r["law"] for r in rows]
    assert log.meta == {"scenario": "iv-eight", "laws": ["nnfobc", "pid"], "output": "torque",
                        "preset": "thesis", "rate_hz": 250.0}


def test_recorder_grows_and_build_copies():
    recorder = FlightLogRecorder(capacity=2)
    rows = _rows(9, np.random.default_rng(2))
    for row in rows:
        recorder.append(TickSample(**row))
    log = recorder.build()
    recorder.append(TickSample(**rows[0]))
    assert len(log) == 9 and len(recorder) == 10
    np.testing.assert_array_equal(log.y[3], rows[3]["y"])


def test_a_log_without_ticks_is_an_error(tmp_path):
    mav = mavlink.MAVLink(None, 1, 191)
    with pytest.raises(FlightLogError, match="no FCTICK"):
        flight_log_from_messages([mav.heartbeat_encode(18, 8, 0, 0, 4)])
    with pytest.raises(FlightLogError, match="no such tlog"):
        read_flight_log(tmp_path / "missing.tlog")


def test_mismatched_shapes_are_refused():
    with pytest.raises(FlightLogError, match="y has shape"):
        FlightLog(t=np.zeros(3), y=np.zeros((2, 6)), y_ref=np.zeros((3, 6)), u=np.zeros((3, 6)),
                  law=np.zeros(3, int), clipped=np.zeros(3, bool), compute_time=np.zeros(3))
