"""plant.autopilot.setpoints: MAVLink setpoints validated and converted to the project's frames."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from plant import frames
from plant.autopilot.setpoints import (
    AttitudeSetpoint,
    InvalidSetpoint,
    attitude_setpoint_from_mavlink,
    torque_setpoint_from_mavlink,
)


def attitude_target(**overrides):
    fields = dict(target_system=1, target_component=1, type_mask=0, q=[1.0, 0.0, 0.0, 0.0],
                  body_roll_rate=0.0, body_pitch_rate=0.0, body_yaw_rate=0.0, thrust=0.5)
    fields.update(overrides)
    return SimpleNamespace(**fields)


def actuator_target(**overrides):
    fields = dict(target_system=1, target_component=1, group_mlx=0, controls=[0.0] * 3 + [0.3] + [0.0] * 4)
    fields.update(overrides)
    return SimpleNamespace(**fields)


def test_attitude_target_is_converted_from_ned_frd() -> None:
    euler_ned = np.array([0.1, 0.2, 0.3])
    q_ned = frames.euler_to_quat(euler_ned)
    sp = attitude_setpoint_from_mavlink(
        attitude_target(q=list(q_ned), body_roll_rate=0.1, body_pitch_rate=0.2, body_yaw_rate=0.3, thrust=0.4),
        1, 1, None)
    assert np.allclose(frames.quat_to_euler(sp.q_nwu_flu), [0.1, -0.2, -0.3])
    assert np.allclose(sp.body_rates_ff, [0.1, -0.2, -0.3])
    assert sp.thrust_norm == 0.4 and not sp.rates_only


def test_type_mask_ignores_rates_thrust_and_attitude() -> None:
    previous = AttitudeSetpoint((1.0, 0.0, 0.0, 0.0), 0.33)
    sp = attitude_setpoint_from_mavlink(
        attitude_target(type_mask=1 | 4 | 64, body_roll_rate=5.0, body_pitch_rate=0.5, body_yaw_rate=5.0,
                        thrust=float("nan")),
        1, 1, previous)
    assert sp.body_rates_ff == (0.0, -0.5, 0.0)
    assert sp.thrust_norm == 0.33  # ignored thrust keeps the previous one, NaN never read
    rates = attitude_setpoint_from_mavlink(
        attitude_target(type_mask=128, q=[float("nan")] * 4, body_yaw_rate=1.0), 1, 1, None)
    assert rates.rates_only and rates.body_rates_ff == (0.0, 0.0, -1.0)


@pytest.mark.parametrize(
    ("overrides", "words"),
    [
        ({"q": [float("nan"), 0.0, 0.0, 0.0]}, "not finite"),
        ({"q": [1.0, 0.0, 0.0, float("inf")]}, "not finite"),
        ({"q": [1.002, 0.0, 0.0, 0.0]}, "norm"),
        ({"q": [0.0, 0.0, 0.0, 0.0]}, "norm"),
        ({"thrust": 1.01}, "thrust"),
        ({"thrust": -0.01}, "thrust"),
        ({"thrust": float("nan")}, "not finite"),
        ({"body_pitch_rate": float("inf")}, "not finite"),
        ({"target_system": 2}, "this is 1/1"),
        ({"target_component": 191}, "this is 1/1"),
        ({"type_mask": 128 | 7}, "ignores"),
    ],
)
def test_invalid_attitude_targets_are_rejected(overrides, words) -> None:
    with pytest.raises(InvalidSetpoint, match=words):
        attitude_setpoint_from_mavlink(attitude_target(**overrides), 1, 1, None)


def test_a_quaternion_within_tolerance_is_accepted_and_normalised() -> None:
    sp = attitude_setpoint_from_mavlink(attitude_target(q=[1.0009, 0.0, 0.0, 0.0]), 1, 1, None)
    assert math.isclose(np.linalg.norm(sp.q_nwu_flu), 1.0)
    broadcast = attitude_setpoint_from_mavlink(attitude_target(target_component=0), 1, 1, None)
    assert broadcast.thrust_norm == 0.5


def test_actuator_target_is_converted_from_frd() -> None:
    sp = torque_setpoint_from_mavlink(actuator_target(controls=[0.1, 0.2, 0.3, 0.6, 0, 0, 0, 0]), 1, 1)
    assert np.allclose(sp.torque_norm, [0.1, -0.2, -0.3])
    assert sp.thrust_norm == 0.6


@pytest.mark.parametrize(
    ("overrides", "words"),
    [
        ({"controls": [1.5, 0, 0, 0.5, 0, 0, 0, 0]}, "torque"),
        ({"controls": [0, 0, -1.01, 0.5, 0, 0, 0, 0]}, "torque"),
        ({"controls": [0, 0, 0, 1.2, 0, 0, 0, 0]}, "thrust"),
        ({"controls": [0, 0, 0, 0.5, float("nan"), 0, 0, 0]}, "not finite"),
        ({"group_mlx": 1}, "group"),
        ({"target_system": 9}, "this is 1/1"),
    ],
)
def test_invalid_actuator_targets_are_rejected(overrides, words) -> None:
    with pytest.raises(InvalidSetpoint, match=words):
        torque_setpoint_from_mavlink(actuator_target(**overrides), 1, 1)
