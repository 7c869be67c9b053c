"""Vehicles as data: the catalogue, the clear errors of a bad file, the nominal vehicle the laws
are told, and vehicles and attitude bandwidths as dimensions of `fcservice eval`."""

from __future__ import annotations

from pathlib import Path

import pytest

from fcservice.control.vehicle import NominalVehicle
from fcservice.errors import UserError
from fcservice.evaluation.matrix import build_cells
from fcservice.evaluation.metrics import compute_metrics
from fcservice.evaluation.sim import simulate
from fcservice.evaluation.vehicles import nominal_vehicle
from plant.params import ParameterError, VehicleParams, load_vehicle, vehicle_names

CASES = Path(__file__).parents[3] / "fcservice" / "evaluation" / "vehicle_cases"


def test_the_catalogue_has_the_four_vehicles_and_thesis_is_table_iii_1():
    assert {"thesis", "sih-1kg", "crazyflie", "quad-2kg"} <= set(vehicle_names())
    assert load_vehicle("thesis") == VehicleParams()
    assert nominal_vehicle(load_vehicle("thesis")) == NominalVehicle()


@pytest.mark.parametrize("name", ["sih-1kg", "crazyflie", "quad-2kg"])
def test_every_vehicle_can_hover_and_its_nominal_vehicle_is_its_own(name):
    params = load_vehicle(name)
    nominal = nominal_vehicle(params)
    assert nominal.mass == params.mass and nominal.arm == params.arm_length
    assert nominal.rotor_speed_min == params.idle_rotor_speed
    assert nominal.hover_thrust < 0.6 * nominal.thrust_max  # room to manoeuvre


@pytest.mark.parametrize(
    ("key", "line", "message"),
    [
        ("ixx", "", "field 'ixx' is missing"),
        ("mass", 'mass = "heavy"', "field 'mass' must be a number"),
        ("mass", "masss = 0.65", "unknown field 'masss'"),
        ("geometry", 'geometry = "x"', "field 'geometry' is 'x'"),
        ("mass", "mass = -1.0", "mass must be positive"),
        ("mass", "mass = [", "not valid TOML"),
    ],
)
def test_a_bad_vehicle_file_names_the_file_and_the_field(tmp_path, key, line, message):
    thesis = (Path(__file__).parents[3] / "plant" / "vehicles" / "thesis.toml").read_text().splitlines()
    path = tmp_path / "bad.toml"
    path.write_text("\n".join([kept for kept in thesis if not kept.startswith(f"{key} ")] + [line]) + "\n")
    with pytest.raises(ParameterError, match=message) as error:
        load_vehicle(path)
    assert str(path) in str(error.value)


def test_an_unknown_vehicle_lists_the_catalogue():
    with pytest.raises(ParameterError, match="crazyflie"):
        load_vehicle("hummingbird")


def test_eval_crosses_vehicles_and_attitude_bandwidths_and_refuses_bad_ones():
    cells = build_cells(["iv-hover"], ["bc"], "tuned", "attitude", 250.0, 1.0, ["thesis", "crazyflie"], [8.0, 30.0])
    assert [(c.vehicle, c.attitude_bandwidth) for c in cells] == [
        ("thesis", 8.0),
        ("thesis", 30.0),
        ("crazyflie", 8.0),
        ("crazyflie", 30.0),
    ]
    with pytest.raises(UserError, match="unknown vehicle"):
        build_cells(["iv-hover"], ["bc"], "tuned", "torque", 250.0, 1.0, ["hummingbird"])
    with pytest.raises(UserError, match="positive"):
        build_cells(["iv-hover"], ["bc"], "tuned", "attitude", 250.0, 1.0, None, [0.0])


def test_a_30_g_quad_flies_the_circle_in_attitude_output_with_presets_from_itself():
    log = simulate(
        str(CASES / "circle-still.toml"),
        "nnfobc",
        output="attitude",
        duration=4.0,
        params=load_vehicle("crazyflie"),
        attitude_bandwidth=15.0,
    )
    metrics = compute_metrics(log)
    assert not metrics["diverged"]
    assert metrics["rmse_position"] < 0.2  # the laws' 2 rad/s position loop, from rest onto the circle
