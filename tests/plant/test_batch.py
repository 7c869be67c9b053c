"""The batched plant: each run is the simulator + autopilot core with its own parameters."""

from __future__ import annotations

import numpy as np

from plant.autopilot.core import AutopilotCore
from plant.autopilot.setpoints import AttitudeSetpoint, TorqueSetpoint
from plant.batch import ATTITUDE_MODE, COMMAND_WIDTH, TORQUE_MODE, BatchPlant, RunWorld, StuckRotor, loss_of_effectiveness
from plant.batch_wind import DrydenGusts, DrydenSpec, dryden_intensity
from plant.params import VehicleParams
from plant.scenario import load_scenario
from plant.simulator import Simulator

PERIOD = 1.0 / 250.0
VEHICLES = [VehicleParams(), VehicleParams(mass=0.8, ixx=9e-3, arm_length=0.25, thrust_coefficient=3.3e-5,
                                           torque_coefficient=7e-7, motor_time_constant=0.03,
                                           drag_coefficient=0.1)]


def _setpoint_rows(k: int, runs: int, mode: int) -> np.ndarray:
    """A scripted, time-varying setpoint per run (the same for the single-run reference)."""
    rows = np.zeros((runs, COMMAND_WIDTH))
    for r in range(runs):
        wobble = 0.02 * np.sin(0.05 * k + r)
        rows[r, 10] = 0.33 + 0.05 * np.sin(0.01 * k)
        if mode == TORQUE_MODE:
            rows[r, 0:3] = [wobble * 0.1, -wobble * 0.1, wobble * 0.01]
        else:
            half = 0.5 * wobble
            rows[r, 3:7] = [np.cos(half), np.sin(half), 0.0, 0.0]
    return rows


def _single(world: RunWorld, mode: int, rows: list[np.ndarray], r: int) -> np.ndarray:
    simulator = Simulator(world.params, world.scenario)
    simulator.reset(rotor_speeds=np.full(4, world.params.hover_rotor_speed))
    core = AutopilotCore(simulator, control_period=PERIOD)
    core.set_armed(True)
    simulator.start_scenario(0.0)
    for row in rows:
        row = row[r]
        if mode == TORQUE_MODE:
            torque_max = world.params.torque_max
            setpoint = TorqueSetpoint(tuple(row[0:3] / torque_max), float(row[10]))
        else:
            setpoint = AttitudeSetpoint(tuple(row[3:7]), float(row[10]), tuple(row[7:10]))
        core.step(setpoint)
    return simulator._x.copy()


def test_each_run_is_the_single_run_simulator_with_its_parameters_and_fault() -> None:
    scenario = load_scenario("iv-hover")
    worlds = [RunWorld(p, s) for p in VEHICLES for s in (scenario, loss_of_effectiveness(scenario, 3, 0.3, 0.5))]
    for mode in (TORQUE_MODE, ATTITUDE_MODE):
        plant = BatchPlant(worlds, PERIOD)
        rows = [_setpoint_rows(k, len(worlds), mode) for k in range(500)]
        for row in rows:
            # the torque rows go in as τ = n ∘ τ_max of each run's vehicle, as the core does
            command = row.copy()
            if mode == TORQUE_MODE:
                command[:, 0:3] = (row[:, 0:3] / plant.torque_max) * plant.torque_max
            plant.step(mode, command)
        for r, world in enumerate(worlds):
            np.testing.assert_allclose(plant.x[r], _single(world, mode, rows, r), rtol=0, atol=1e-9)
    # the fault made a difference: the faulty twin is elsewhere
    assert np.abs(plant.x[0, :3] - plant.x[1, :3]).max() > 1e-3


def test_a_stuck_rotor_and_a_run_that_blows_up_do_not_stop_the_others() -> None:
    scenario = load_scenario("iv-hover")
    worlds = [RunWorld(VehicleParams(), scenario), RunWorld(VehicleParams(), scenario, stuck=StuckRotor(2, 0.2))]
    plant = BatchPlant(worlds, PERIOD)
    command = _setpoint_rows(0, 2, TORQUE_MODE)
    bad = command.copy()
    for k in range(200):
        bad[:, 0:3] = command[:, 0:3]
        if k == 150:
            bad[1, 0] = np.nan   # run 1 gets a non-finite setpoint
        plant.step(TORQUE_MODE, bad)
    assert plant.failed.tolist() == [False, True]
    assert np.isfinite(plant.x).all()            # the failed run kept its last finite state
    assert plant.t == 200 * PERIOD               # and the batch went on
    single = _single(worlds[0], TORQUE_MODE, [command] * 200, 0)
    np.testing.assert_allclose(plant.x[0], single, rtol=0, atol=1e-9)


def test_dryden_gusts_have_the_standard_intensity_and_depend_only_on_their_own_seed() -> None:
    spec = DrydenSpec(w20=8.0, altitude=20.0)
    sigma, length = dryden_intensity(spec.altitude, spec.w20)
    assert sigma[2] == 0.1 * 8.0 and sigma[0] > sigma[2] and length[0] > length[2]
    dt = 1e-3
    alone = DrydenGusts([spec], [np.random.default_rng(7)], dt).block(200_000)
    pair = DrydenGusts([DrydenSpec(w20=3.0), spec], [np.random.default_rng(1), np.random.default_rng(7)],
                       dt).block(200_000)
    np.testing.assert_array_equal(alone[0], pair[1])
    # stationary from the start: across many seeds, every time has the standard's σ
    many = DrydenGusts([spec] * 400, [np.random.default_rng(s) for s in range(400)], dt).block(2000)
    gust = many - np.array([8.0, 0.0, 0.0])
    for k in (0, 1999):
        np.testing.assert_allclose(gust[:, k].std(axis=0), sigma, rtol=0.15)
    # and correlated over the scale length: the vertical gust decorrelates faster than the along-wind one
    lag = 1000
    correlation = [np.corrcoef(gust[:, 0, i], gust[:, lag, i])[0, 1] for i in range(3)]
    expected = np.exp(-8.0 * lag * dt / length)
    np.testing.assert_allclose(correlation, expected, atol=0.15)
    assert correlation[2] < correlation[0]
