"""A batched chunk is the same flight as `fcservice sim`, run by run."""

from __future__ import annotations

import numpy as np
import pytest

from fcservice.campaign.flight import RunSpec, fly_chunk
from fcservice.evaluation.metrics import compute_metrics
from fcservice.control.vehicle import NominalVehicle
from fcservice.evaluation.sim import simulate
from plant.batch import RunWorld, loss_of_effectiveness
from plant.batch_sensors import SensorSpec
from plant.params import VehicleParams
from plant.scenario import load_scenario

DURATION = 4.0
VARIED = VehicleParams(mass=0.8, ixx=9e-3, arm_length=0.25, thrust_coefficient=3.3e-5,
                       torque_coefficient=7e-7, motor_time_constant=0.03, drag_coefficient=0.1)


@pytest.mark.parametrize("law, output", [("nnfobc", "torque"), ("pid", "attitude")])
def test_each_run_of_a_chunk_is_fcservice_sim_with_its_parameters(law: str, output: str) -> None:
    scenario = load_scenario("iv-circle")
    worlds = [RunWorld(VehicleParams(), scenario), RunWorld(VARIED, loss_of_effectiveness(scenario, 2, 0.3, 1.0))]
    result = fly_chunk(scenario, law, [RunSpec(w) for w in worlds], output=output, duration=DURATION, record=True)
    for r, (world, batched) in enumerate(zip(worlds, result.logs)):
        # the campaign's laws are told the nominal vehicle, whatever each run's sample flies
        log = simulate(world.scenario, law, output=output, duration=DURATION, params=world.params,
                       told=NominalVehicle())
        assert len(batched) == len(log)
        np.testing.assert_allclose(batched.y, log.y, rtol=0, atol=1e-9)
        np.testing.assert_allclose(batched.u, log.u, rtol=0, atol=1e-9)
        np.testing.assert_allclose(batched.y_ref, log.y_ref, rtol=0, atol=1e-9)
        expected = compute_metrics(log)
        for key in ("rmse_position", "rmse_rotation", "maxae_position", "rmse_position_euclidean",
                    "saturation_pct", "chattering_x", "effort_rms_z", "diverged"):
            assert abs(result.metrics[key][r] - expected[key]) < 1e-9, key


def test_a_diverging_run_is_frozen_and_the_chunk_flies_on() -> None:
    scenario = load_scenario("iv-circle")
    dead = loss_of_effectiveness(scenario, 1, 1.0, 1.0)   # rotor 1 gone at 1 s: it flips
    runs = [RunSpec(RunWorld(VehicleParams(), scenario)), RunSpec(RunWorld(VehicleParams(), dead))]
    result = fly_chunk(scenario, "bc", runs, duration=DURATION)
    assert result.metrics["diverged"].tolist() == [0.0, 1.0]
    assert result.divergence[0] == "" and result.divergence[1] in ("tilt", "rate", "envelope")
    assert 1.0 < result.diverged_at[1] < DURATION
    assert result.metrics["samples"][1] < result.metrics["samples"][0] == DURATION * 250
    solo = fly_chunk(scenario, "bc", runs[:1], duration=DURATION)
    assert solo.metrics["rmse_position"][0] == pytest.approx(result.metrics["rmse_position"][0], abs=1e-9)


def test_noise_is_per_run_so_a_run_does_not_depend_on_its_companions() -> None:
    scenario = load_scenario("iv-hover")
    noisy = RunSpec(RunWorld(VehicleParams(), scenario),
                    SensorSpec(position_noise=0.02, attitude_noise=0.01, rate_noise=0.02, rate_bias=0.01, delay=2),
                    latency=0.002, jitter=0.002, seed=11)
    other = RunSpec(RunWorld(VARIED, scenario), SensorSpec(position_noise=0.05), seed=3)
    pair = fly_chunk(scenario, "pid", [other, noisy], duration=2.0)
    alone = fly_chunk(scenario, "pid", [noisy], duration=2.0)
    reseeded = fly_chunk(scenario, "pid", [RunSpec(noisy.world, noisy.sensors, noisy.latency, noisy.jitter, seed=12)],
                         duration=2.0)
    assert pair.metrics["rmse_position"][1] == pytest.approx(alone.metrics["rmse_position"][0], abs=1e-9)
    assert reseeded.metrics["rmse_position"][0] != alone.metrics["rmse_position"][0]
