"""The mission's pure decisions (`mission_rules`), each on hand-worked cases: where an attempt of
the flow resumes, where the take-off goes, what a ground station's target means, when the
service's own descent has touched down, and when a wait speaks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from fcservice.control.types import Reference
from fcservice.guidance import phases
from fcservice.service.mission_rules import (
    FIRST_WAIT_NOTE,
    Touchdown,
    ground_station_target,
    next_wait_note,
    resume_from,
    start_pose,
)
from plant.scenario import load_scenario

YAW_IGNORED = mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
CURRENT = Reference(position=np.array([1.0, 2.0, 3.0]), yaw=0.5)


@pytest.mark.parametrize(
    ("flown", "gimbal", "on_ground", "armed", "resume"),
    [
        (False, False, True, False, "ground"),  # a fresh start on the ground: take off
        (False, False, False, True, "air"),  # a link loss in the air: hold where it is
        (True, False, True, False, "done"),  # lost after landing and disarming: nothing left
        (True, False, True, True, "ground"),  # landed but still armed: the flow goes on
        (False, True, True, False, "air"),  # the test stand never takes off: hold the attitude
        (True, True, False, False, "done"),
    ],
)
def test_where_an_attempt_resumes(flown, gimbal, on_ground, armed, resume):
    assert resume_from(flown, gimbal, on_ground, armed) == resume


def test_the_take_off_goes_to_the_scenario_start_or_straight_up_to_the_hold_altitude():
    scenario = load_scenario("iv-hover")
    start, yaw = start_pose(scenario, np.array([5.0, 5.0, 0.0]), 1.0, hold_altitude=2.0)
    assert np.array_equal(start, scenario.initial.position) and yaw == float(scenario.initial.euler[2])
    here = np.array([5.0, -1.0, 0.05])
    start, yaw = start_pose(None, here, 1.0, hold_altitude=2.0)
    assert start.tolist() == [5.0, -1.0, 2.0] and yaw == 1.0 and here[2] == 0.05  # the vehicle's array untouched


def _target(x=0.0, y=0.0, z=0.0, yaw=0.0, type_mask=0, component=191, frame=mavlink.MAV_FRAME_LOCAL_NED):
    return mavlink.MAVLink_set_position_target_local_ned_message(
        0, 1, component, frame, type_mask, x, y, z, 0, 0, 0, 0, 0, 0, yaw, 0
    )


def test_a_ground_station_target_in_ned_becomes_a_hold_in_nwu():
    # NED (north 4, east 1, down −2) is NWU (4, −1, 2); NED yaw +90° (east) is NWU −90°
    hold = ground_station_target(_target(4.0, 1.0, -2.0, math.pi / 2), CURRENT)
    assert hold is not None and hold.position == pytest.approx((4.0, -1.0, 2.0))
    assert hold.yaw == pytest.approx(-math.pi / 2)


def test_what_the_target_leaves_out_is_kept_from_the_current_reference():
    hold = ground_station_target(_target(9.0, 9.0, -9.0, type_mask=0b111 | YAW_IGNORED), CURRENT)
    assert hold == phases.Hold((1.0, 2.0, 3.0), 0.5)


def test_a_target_in_the_ground_is_lifted_and_a_foreign_or_broken_one_ignored():
    lifted = ground_station_target(_target(0.0, 0.0, 5.0, type_mask=YAW_IGNORED), CURRENT)
    assert lifted is not None and lifted.position is not None and lifted.position[2] == 0.3
    assert ground_station_target(_target(component=1), CURRENT) is None  # for the autopilot, not us
    assert ground_station_target(_target(frame=mavlink.MAV_FRAME_BODY_NED), CURRENT) is None
    assert ground_station_target(_target(yaw=math.nan), CURRENT) is None
    assert ground_station_target(_target(x=math.inf, type_mask=YAW_IGNORED), CURRENT) is None


def _descent(z: float) -> Reference:
    return Reference(position=np.array([0.0, 0.0, z]))


def test_touchdown_when_the_reference_is_below_ground_and_the_vehicle_has_stopped_for_the_hold():
    below = _descent(-phases.LAND_BELOW_GROUND)
    touchdown = Touchdown(hold=0.5)
    assert not touchdown.update(0.0, None, _descent(0.5), 0.0)  # still descending by the reference
    assert not touchdown.update(1.0, None, below, -0.5)  # the vehicle still moving down
    assert not touchdown.update(1.1, None, below, 0.1)  # slow from here
    assert not touchdown.update(1.5, None, below, -0.1)
    assert not touchdown.update(1.55, None, below, 0.3)  # moving again: the hold starts over
    assert not touchdown.update(1.6, None, below, 0.0)
    assert not touchdown.update(2.0, None, below, 0.0)
    assert touchdown.update(2.1, None, below, 0.0)  # 0.5 s slow since 1.6


def test_touchdown_at_once_when_the_autopilot_says_landed_and_never_without_a_state():
    assert Touchdown(hold=0.5).update(0.0, True, _descent(1.0), -1.0)
    touchdown = Touchdown(hold=0.0)
    assert not touchdown.update(0.0, False, _descent(-phases.LAND_BELOW_GROUND), None)


def test_a_wait_speaks_after_a_second_then_on_every_fifth_second():
    assert FIRST_WAIT_NOTE == 1.0
    assert [next_wait_note(w) for w in (1.0, 4.9, 5.0, 12.3)] == [5.0, 5.0, 10.0, 15.0]
