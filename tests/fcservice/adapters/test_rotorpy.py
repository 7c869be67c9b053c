"""The laws flown in rotorpy through `fcservice.adapters.rotorpy` (skipped without rotorpy).

GIVEN rotorpy's Hummingbird (its own dynamics, aero drag and motor lag, RK23)
WHEN  a law of this library flies it through the adapter, in both control abstractions
THEN  it holds a hover from an offset start and tracks the start of a 1 m circle like rotorpy's
      own SE3 controller flown by the same loop; the vehicle's parameters and the frames convert
      as rotorpy means them.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("rotorpy")

from rotorpy.controllers.quadrotor_control import SE3Control  # noqa: E402
from rotorpy.trajectories.circular_traj import ThreeDCircularTraj  # noqa: E402
from rotorpy.trajectories.hover_traj import HoverTraj  # noqa: E402
from rotorpy.vehicles.crazyflie_params import quad_params as crazyflie  # noqa: E402
from rotorpy.vehicles.hummingbird_params import quad_params as hummingbird  # noqa: E402
from rotorpy.vehicles.multirotor import Multirotor  # noqa: E402
from rotorpy.wind.default_winds import NoWind  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from fcservice.adapters.rotorpy import RotorpyController, fly, hover_rotor_speed, nominal_vehicle  # noqa: E402
from plant.frames import quat_to_euler, quat_xyzw_to_wxyz  # noqa: E402

RATE_HZ = 250.0
LAWS = ("px4pid", "nnfobc")


def _vehicle(abstraction: str, position: np.ndarray, velocity: np.ndarray | None = None) -> Multirotor:
    start = {"x": np.array(position, dtype=float), "v": np.zeros(3) if velocity is None else np.array(velocity),
             "q": np.array([0.0, 0.0, 0.0, 1.0]), "w": np.zeros(3), "wind": np.zeros(3),
             "rotor_speeds": np.full(4, hover_rotor_speed(hummingbird))}
    return Multirotor(hummingbird, initial_state=start, control_abstraction=abstraction, aero=True,
                      integrator_kwargs={"method": "RK23", "first_step": 1.0 / RATE_HZ})


def test_nominal_vehicle_is_rotorpys_vehicle_with_its_largest_moments():
    for params in (hummingbird, crazyflie):
        vehicle = nominal_vehicle(params)
        assert (vehicle.mass, vehicle.ixx, vehicle.izz) == (params["mass"], params["Ixx"], params["Izz"])
        # X frame: two rotors at full speed on one side, each |y| from the roll axis
        rotors = np.array(list(params["rotor_pos"].values()))
        roll_max = 2.0 * params["k_eta"] * params["rotor_speed_max"] ** 2 * abs(rotors[0, 1])
        assert vehicle.torque_max[0] == pytest.approx(roll_max, rel=1e-9)
        assert vehicle.thrust_max == pytest.approx(4 * params["k_eta"] * params["rotor_speed_max"] ** 2)


def test_rotorpy_quaternions_are_scalar_last_and_convert_to_the_same_attitude():
    euler = np.array([0.1, -0.2, 2.0])  # roll, pitch, yaw (ZYX), world z up in both
    xyzw = Rotation.from_euler("ZYX", euler[::-1]).as_quat()
    np.testing.assert_allclose(quat_to_euler(quat_xyzw_to_wxyz(xyzw)), euler, atol=1e-12)


# Measured: PX4PID in torque output is still 54 mm off after 4 s (its position loop through pid's
# attitude cascade on this vehicle; in attitude output, through rotorpy's loop, it holds).
SLOW_HOVER = pytest.mark.xfail(strict=True, reason="px4pid torque output: 54 mm after 4 s (docs/rotorpy.md)")


@pytest.mark.parametrize(
    "law, abstraction",
    [pytest.param("px4pid", "cmd_ctbm", marks=SLOW_HOVER), ("px4pid", "cmd_ctatt"), ("nnfobc", "cmd_ctbm"),
     ("nnfobc", "cmd_ctatt")],
)
def test_a_law_holds_hover_in_rotorpy_from_an_offset_start(law, abstraction):
    goal = np.array([0.0, 0.0, 1.0])
    controller = RotorpyController(hummingbird, abstraction, law=law, rate_hz=RATE_HZ)
    flight = fly(_vehicle(abstraction, goal + [0.2, -0.1, -0.1]), controller, HoverTraj(goal), NoWind(), 4.0,
                 1.0 / RATE_HZ)
    assert flight.crashed is None and flight.diverged is None
    error = np.linalg.norm(flight.position - flight.reference, axis=1)
    assert error[-1] < 0.05, f"{law} {abstraction}: still {error[-1]:.3f} m off after 4 s"
    assert error.max() < 0.35


def test_two_laws_and_se3_fly_the_start_of_a_circle_through_the_same_loop():
    circle = ThreeDCircularTraj(radius=np.array([1.0, 1.0, 0.0]), freq=np.array([0.2, 0.2, 0.0]))
    start = circle.update(0.0)
    rmse = {}
    for law in (*LAWS, "se3"):
        abstraction = "cmd_motor_speeds" if law == "se3" else "cmd_ctbm"
        controller = SE3Control(hummingbird) if law == "se3" else RotorpyController(hummingbird, abstraction, law=law,
                                                                                    rate_hz=RATE_HZ)
        flight = fly(_vehicle(abstraction, start["x"], start["x_dot"]), controller, circle, NoWind(), 3.0,
                     1.0 / RATE_HZ)
        assert flight.crashed is None and flight.diverged is None, law
        rmse[law] = flight.rmse
    # SE3 with its own gains is the yardstick: each law within a circle's few tenths of it
    assert rmse["se3"] < 0.15
    for law in LAWS:
        assert math.isfinite(rmse[law]) and rmse[law] < 0.5, rmse


def test_an_unknown_control_abstraction_is_refused():
    with pytest.raises(ValueError, match="cmd_ctbm, cmd_ctatt"):
        RotorpyController(hummingbird, "cmd_motor_speeds")
