"""A vehicle that misbehaves mid-flight, end to end: `fcplant` and `fcservice run` as processes,
with a real MAVLink UDP relay between them (`support.mavlink_relay`) that withholds what a
faulty autopilot or link would: the land detector's "landed", the state stream, most states.

- never reports landed: the service waits `LandingRules.landed_timeout` of vehicle time at
  minimum thrust, hands the landing to the autopilot (NAV_LAND), which lands and disarms; the
  service exits 1 saying why;
- ODOMETRY stops: noticed `STATE_LOSS_S` after the last state (wall time, while the vehicle
  still talks), the landing handed to the autopilot (it has its own estimate, the service has
  none), exit 1 with the reason;
- ODOMETRY slows to a third: the laws fly on the actual interval, one warning, exit 0.
"""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from fcservice.control.cascade import RATE_MARGIN
from fcservice.flightlog import read_flight_log
from fcservice.service.app import STATE_LOSS_S
from fcservice.service.vehicle.px4 import PX4
from plant.link import free_local_port
from support.mavlink_relay import Relay, never_landed, odometry_thinned
from support.vehicle_probe import custom_main_mode

from .conftest import STATE_PERIOD, Plant, run_folder_of, run_summary

pytestmark = pytest.mark.e2e

_AUTO_LAND = (4, 6)  # PX4's AUTO.LAND: custom main mode, sub mode
@contextmanager
def relayed(keep, tmp_path: Path, lockstep: bool = True) -> Iterator[tuple[Relay, int]]:
    """A relay with `keep` in front of the service's port and a fcplant behind it (lockstep,
    or in real time); yields the relay and the service's port."""
    service_port = free_local_port()
    relay = Relay(service_port, keep).start()
    plant = Plant(relay.vehicle_port, free_local_port(), "iv-hover", tmp_path / "plant.log")
    if lockstep:
        plant.start()
    else:  # real time: states the relay drops are not waited for by a lockstep clock
        plant.process = subprocess.Popen(
            [sys.executable, "-m", "plant", "--api", f"127.0.0.1:{relay.vehicle_port}", "--api-bind", "127.0.0.1:0",
             "--no-gcs", "--scenario", "iv-hover"], stdout=plant.log.open("ab"), stderr=subprocess.STDOUT)
    try:
        yield relay, service_port
    finally:
        plant.kill()
        relay.close()


def fly(service_port: int, out: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "fcservice", "run", "--vehicle", f"udpin:127.0.0.1:{service_port}",
                           "--out", str(out), "--scenario", "iv-hover", "--quiet", *args],
                          capture_output=True, text=True, timeout=240)


def event_time(summary: dict, starts: str, clock: str = "sim_time") -> float:
    (time_,) = [e[clock] for e in summary["events"] if e["event"].startswith(starts)]
    return time_


def test_a_vehicle_that_never_reports_landed_gets_its_landing_handed_over(tmp_path):
    rules = PX4().landing
    with relayed(never_landed(), tmp_path) as (relay, port):
        done = fly(port, tmp_path / "runs", "--duration", "1")
        # the autopilot's own landing, after the service has gone: AUTO.LAND, then disarmed
        modes = [(custom_main_mode(custom), base) for _, base, custom in relay.heartbeats]
    assert done.returncode == 1, done.stdout + done.stderr
    summary = run_summary(run_folder_of(tmp_path / "runs"))
    why = f"the vehicle did not report landed within {rules.landed_timeout:g} s"
    assert summary["result"] == f"aborted: {why}; landing handed to the autopilot, the autopilot disarmed"
    waited = event_time(summary, why) - event_time(summary, "touchdown")
    # bounded, on vehicle time; a loaded machine may handle the state that crosses the bound a few
    # periods late (CI once measured 15.024 s), so the tolerance is a quarter second, not a period
    assert waited == pytest.approx(rules.landed_timeout, abs=0.25)
    assert not modes[-1][1] & 128, modes  # MAV_MODE_FLAG_SAFETY_ARMED: disarmed by the autopilot


def test_an_odometry_stream_that_stops_mid_flight_is_noticed_and_the_landing_handed_over(tmp_path):
    with relayed(odometry_thinned(after_s=1.0, keep_one_in=0), tmp_path) as (relay, port):
        done = fly(port, tmp_path / "runs", "--duration", "5")
        last_state = relay.last_kept["ODOMETRY"]
        time.sleep(1.0)  # the autopilot takes the landing over
        modes = [custom_main_mode(custom) for _, _, custom in relay.heartbeats]
    assert done.returncode == 1, done.stdout + done.stderr
    summary = run_summary(run_folder_of(tmp_path / "runs"))
    assert summary["result"].startswith("aborted: the vehicle's ODOMETRY stream stopped at vehicle time"), summary
    noticed = event_time(summary, "flight aborted: the vehicle's ODOMETRY", "wall_time") - last_state
    # not before STATE_LOSS_S of silence; the upper bound is the watchdog's pace plus a loaded machine's slack
    assert STATE_LOSS_S <= noticed < STATE_LOSS_S + 2.0, noticed
    assert any(e["event"].startswith("flight aborted: landing handed to the autopilot (NAV_LAND, MAV_RESULT 0)")
               for e in summary["events"]), summary["events"]
    assert _AUTO_LAND in modes, modes


def test_an_odometry_stream_that_slows_mid_flight_is_flown_on_its_interval_with_one_warning(tmp_path):
    slowdown = 3
    with relayed(odometry_thinned(after_s=1.0, keep_one_in=slowdown), tmp_path, lockstep=False) as (_, port):
        done = fly(port, tmp_path / "runs", "--duration", "2", "--rate", str(round(1 / STATE_PERIOD)))
    assert done.returncode == 0, done.stdout + done.stderr
    folder = run_folder_of(tmp_path / "runs")
    summary = run_summary(folder)
    assert summary["result"] == "landed"
    warnings = [e["event"] for e in summary["events"] if "slower than FC_RATE_HZ" in e["event"]]
    assert len(warnings) == 1, summary["events"]
    said_hz = float(warnings[0].split(" Hz (")[1].split(" Hz")[0])
    # said as the library's running mean crosses its margin (it lags the drop), after the drop
    assert said_hz < RATE_MARGIN / STATE_PERIOD
    assert event_time(summary, "the vehicle's state comes slower") > event_time(summary, "taking off")
    log = read_flight_log(folder / "flight.tlog")
    periods = np.diff(log.t)
    # every tick of the scenario on a state the relay let through: the laws' interval is 3 periods
    assert np.median(periods) == pytest.approx(slowdown * STATE_PERIOD, abs=1e-3)
    assert log.t[-1] == pytest.approx(2.0, abs=slowdown * STATE_PERIOD + 0.25)
