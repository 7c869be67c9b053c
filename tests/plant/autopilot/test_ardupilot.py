"""plant.autopilot.ardupilot: ArduCopter's dialect as pure rules, against the figures measured on its SITL."""

from __future__ import annotations

import pytest

from plant.autopilot import ardupilot
from plant.autopilot.modes import Mode, ModeState, SystemStatus
from plant.autopilot.params import ARDUPILOT_PARAMETERS, encode_param_value, spec_by_name


def test_copter_mode_numbers_and_the_words_for_the_others() -> None:
    assert ardupilot.copter_mode(20) == (Mode.GUIDED_NOGPS, "")
    assert ardupilot.copter_mode(4) == (Mode.GUIDED, "")
    assert ardupilot.copter_mode(9) == (Mode.AUTO_LAND, "")
    assert ardupilot.copter_mode(99) == (None, "No such mode 99")  # measured on the SITL
    mode, text = ardupilot.copter_mode(1)  # ACRO: ArduCopter's, not flown here
    assert mode is None and "not flown by fcplant" in text
    assert all(ardupilot.COPTER_MODE_NUMBERS[m] == n for n, m in ardupilot.COPTER_MODES.items())


def test_heartbeat_fields_as_measured() -> None:
    assert ardupilot.base_mode(False) == 81 and ardupilot.base_mode(True) == 209
    armed = ModeState(mode=Mode.GUIDED_NOGPS, armed=True)
    assert ardupilot.system_status(armed, landed=True) is SystemStatus.STANDBY  # armed on the ground
    assert ardupilot.system_status(armed, landed=False) is SystemStatus.ACTIVE


@pytest.mark.parametrize("thrust, climb", [(0.5, 0.0), (0.8, 1.5), (1.0, 2.5), (0.3, -0.6), (0.0, -1.5)])
def test_the_thrust_field_as_a_climb_rate_demand(thrust: float, climb: float) -> None:
    assert ardupilot.climb_rate_demand(thrust, speed_up=2.5, speed_down=1.5) == pytest.approx(climb)


def test_the_climb_rate_loop_hovers_at_the_hover_thrust_and_pushes_toward_the_demand() -> None:
    assert ardupilot.climb_rate_thrust(0.0, 0.0, 1.0, 0.39) == pytest.approx(0.39)
    assert ardupilot.climb_rate_thrust(1.0, 0.0, 1.0, 0.39) > 0.39 > ardupilot.climb_rate_thrust(-1.0, 0.0, 1.0, 0.39)
    assert ardupilot.climb_rate_thrust(0.0, 0.0, 0.9, 0.39) > 0.39  # tilted: more thrust for the same lift


def test_arming_waits_for_the_ekf_unless_every_check_is_skipped() -> None:
    assert not ardupilot.arming_ready(20.0, skip_checks=False, ekf_ready_s=29.0)
    assert ardupilot.arming_ready(29.0, skip_checks=False, ekf_ready_s=29.0)
    assert ardupilot.arming_ready(9.0, skip_checks=True, ekf_ready_s=29.0)
    assert not ardupilot.arming_ready(5.0, skip_checks=True, ekf_ready_s=29.0)


def test_parameters_are_ardupilots_and_c_cast() -> None:
    names = [spec.name for spec in ARDUPILOT_PARAMETERS]
    for name in ("GUID_OPTIONS", "GUID_TIMEOUT", "MOT_THST_HOVER", "ARMING_SKIPCHK", "WP_SPD_UP", "LAND_SPD_MS"):
        assert name in names
    assert "COM_OF_LOSS_T" not in names and "MPC_LAND_SPEED" not in names
    assert encode_param_value(spec_by_name("GUID_OPTIONS"), 8, bytewise=False) == 8.0


def test_the_motors_spool_up_for_a_while_after_the_first_positive_thrust() -> None:
    assert not ardupilot.spooled(None, 100.0)  # no positive thrust asked since arming
    assert not ardupilot.spooled(10.0, 10.0 + ardupilot.SPOOL_UP_S - 0.01)
    assert ardupilot.spooled(10.0, 10.0 + ardupilot.SPOOL_UP_S)
