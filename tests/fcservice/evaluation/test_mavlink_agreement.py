"""An in-process run and a lockstep MAVLink flight of the same scenario and law agree.

They share the controller, the autopilot core and the simulator; what differs is transport
(float32 fields, NED/FRD conversions and back, lockstep timing) and what comes before scenario
time 0: over MAVLink the vehicle takes off to the start state and holds it 2 s with the law
already running, in process the law starts at t = 0 in that state (scenarios.md). BC keeps no
memory but its command filter, so for it what is left is timing: measured under load, the
MAVLink flight's first two or three ticks of scenario time see the same, not yet advanced,
state, and the RMSE and MaxAE sums then differ by up to 0.8 % (attitude output) and 3.5 %
(torque output) from run to run. The stated tolerance is 5 %. An adaptive law does not agree:
NNFOBC's weights have learned during the take-off over MAVLink and start from their initial
values in process (measured on iv-hover, 6 s, torque: RMSE position 0.104 m over MAVLink
against 0.202 m in process), which is a difference of the experiment, not of the transport.
"""

import asyncio
import subprocess

import pytest

app = pytest.importorskip("fcservice.service.cli", reason="the service is not built yet")
pytest.importorskip("plant.cli", reason="the plant's command line is not built yet")
demo = pytest.importorskip("fcservice.demo", reason="the demo helpers are not built yet")

from fcservice.evaluation.metrics import compute_metrics  # noqa: E402
from fcservice.evaluation.sim import simulate  # noqa: E402
from fcservice.flightlog import read_flight_log  # noqa: E402
from fcservice.service.options import ServiceOptions  # noqa: E402
from plant.link import free_local_port

# iv-eight's first seconds: a 2 m climb and a 0.5 rad yaw step, so both sums are non-zero
SCENARIO, DURATION, RATE_HZ = "iv-eight", 4.0, 250
#: Relative agreement on the RMSE and MaxAE sums, plus an absolute floor for near-zero values.
RELATIVE, ABSOLUTE = 0.05, 1e-3


async def _mavlink_flight(tmp_path, law: str, output: str):
    api_port, gcs_port = free_local_port(), free_local_port()
    with (tmp_path / "plant.log").open("wb") as plant_log:
        # the in-process simulation's autopilot is the ideal one (exact state every period):
        # the same vehicle over MAVLink, so only the transport differs
        plant = subprocess.Popen(demo.plant_command(api_port, gcs_port, SCENARIO, RATE_HZ) + ["--fidelity", "ideal"],
                                 stdout=plant_log, stderr=subprocess.STDOUT)
        try:
            options = ServiceOptions(vehicle_url=f"udpin:127.0.0.1:{api_port}",
                                         scenario=SCENARIO, law=law, output=output,
                                         preset="tuned", rate_hz=RATE_HZ, duration=DURATION,
                                         out_dir=tmp_path, quiet=True)
            run_dir = tmp_path / "mavlink"
            async with asyncio.timeout(240):
                await app.fly(options, run_dir)
        finally:
            plant.terminate()
            await asyncio.to_thread(plant.wait, 10)
    return read_flight_log(run_dir / "flight.tlog")


@pytest.mark.timeout(300)
@pytest.mark.parametrize(("law", "output"), [("bc", "attitude"), ("bc", "torque")])
async def test_in_process_and_lockstep_mavlink_agree_on_rmse(tmp_path, law, output):
    mavlink_log = await _mavlink_flight(tmp_path, law, output)
    local_log = simulate(SCENARIO, law, output=output, rate_hz=RATE_HZ, duration=DURATION)
    over_mavlink, in_process = compute_metrics(mavlink_log), compute_metrics(local_log)
    print({k: (over_mavlink[k], in_process[k]) for k in ("rmse_position", "rmse_rotation",
                                                          "maxae_position", "samples")})
    # the service may log a tick or two past the end of scenario time
    assert abs(over_mavlink["samples"] - in_process["samples"]) <= 0.005 * in_process["samples"]
    for key in ("rmse_position", "rmse_rotation", "maxae_position", "maxae_rotation"):
        assert over_mavlink[key] == pytest.approx(in_process[key], rel=RELATIVE, abs=ABSOLUTE), key
