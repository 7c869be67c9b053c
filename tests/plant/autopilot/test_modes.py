"""plant.autopilot.modes: PX4's custom_mode encoding and the OFFBOARD / arming / failsafe rules."""

from __future__ import annotations

import pytest

from plant.autopilot.modes import (
    LossAction,
    Mode,
    ModeState,
    SystemStatus,
    custom_mode,
    decode_custom_mode,
    on_landed,
    on_takeoff_height,
    on_setpoint,
    on_tick,
    request_arm,
    request_mode,
    stream_alive,
)


def streaming(state: ModeState, start: float, stop: float, period: float) -> ModeState:
    t = start
    while t <= stop + 1e-12:
        state = on_setpoint(state, t)
        t += period
    return state


@pytest.mark.parametrize(
    ("mode", "value"),
    [
        (Mode.OFFBOARD, 6 << 16),
        (Mode.POSCTL, 3 << 16),
        (Mode.AUTO_LAND, (4 << 16) | (6 << 24)),
        (Mode.AUTO_LOITER, (4 << 16) | (3 << 24)),
        (Mode.AUTO_TAKEOFF, (4 << 16) | (2 << 24)),
    ],
)
def test_custom_mode_is_px4_encoding_and_round_trips(mode: Mode, value: int) -> None:
    assert custom_mode(mode) == value
    assert decode_custom_mode(value) is mode


def test_unknown_modes_decode_to_none_and_sub_mode_only_matters_in_auto() -> None:
    assert decode_custom_mode(1 << 16) is None  # MANUAL: not flown by the plant
    assert decode_custom_mode(4 << 16) is None  # AUTO without sub mode = mission
    assert decode_custom_mode((6 << 16) | (3 << 24)) is Mode.OFFBOARD


def test_offboard_is_refused_without_a_stream_and_accepted_with_one() -> None:
    state = ModeState()
    refused, outcome = request_mode(state, Mode.OFFBOARD, now=1.0)
    assert not outcome.accepted and "setpoint" in outcome.text
    assert refused.mode is Mode.POSCTL
    one = on_setpoint(state, 1.0)
    assert not request_mode(one, Mode.OFFBOARD, 1.0)[1].accepted  # one setpoint is no stream
    stream = streaming(state, 1.0, 2.0, 0.1)
    accepted, outcome = request_mode(stream, Mode.OFFBOARD, 2.0)
    assert outcome.accepted and accepted.mode is Mode.OFFBOARD


def test_a_stream_slower_than_2_hz_is_no_stream() -> None:
    slow = streaming(ModeState(), 0.0, 3.0, 0.6)
    assert not stream_alive(slow, 3.0)
    fast = streaming(ModeState(), 0.0, 3.0, 0.45)
    assert stream_alive(fast, 2.7)
    assert not stream_alive(fast, 2.7 + 0.51)


def test_offboard_loss_after_the_timeout_runs_the_loss_action() -> None:
    state = streaming(ModeState(armed=True), 0.0, 1.0, 0.01)
    state, _ = request_mode(state, Mode.OFFBOARD, 1.0)
    last = state.last_setpoint
    kept, text = on_tick(state, last + 0.999, 1.0, LossAction.POSITION)
    assert kept.mode is Mode.OFFBOARD and text == ""
    lost, text = on_tick(state, last + 1.004, 1.0, LossAction.POSITION)
    assert lost.mode is Mode.POSCTL and lost.failsafe and "lost" in text
    assert lost.system_status is SystemStatus.CRITICAL
    landing, _ = on_tick(state, last + 1.5, 1.0, LossAction.LAND)
    assert landing.mode is Mode.AUTO_LAND
    again, text = on_tick(lost, last + 5.0, 1.0, LossAction.POSITION)
    assert again == lost and text == ""  # announced once


def test_arming_rules() -> None:
    state = ModeState()
    armed, outcome = request_arm(state, True, force=False, landed=True, now=0.0)
    assert outcome.accepted and armed.armed and armed.system_status is SystemStatus.ACTIVE
    kept, outcome = request_arm(armed, False, force=False, landed=False, now=0.0)
    assert not outcome.accepted and kept.armed  # no disarm in the air
    forced, outcome = request_arm(armed, False, force=True, landed=False, now=0.0)
    assert outcome.accepted and not forced.armed
    offboard = ModeState(mode=Mode.OFFBOARD)
    assert not request_arm(offboard, True, False, True, 5.0)[1].accepted  # stale offboard


def test_takeoff_needs_arming_and_landing_disarms() -> None:
    assert not request_mode(ModeState(), Mode.AUTO_TAKEOFF, 0.0)[1].accepted
    landing = ModeState(mode=Mode.AUTO_LAND, armed=True)
    landed, text = on_landed(landing)
    assert not landed.armed and text
    hovering = ModeState(mode=Mode.OFFBOARD, armed=True)
    assert on_landed(hovering) == (hovering, "")


def test_a_takeoff_that_reached_its_height_holds() -> None:
    state, text = on_takeoff_height(ModeState(mode=Mode.AUTO_TAKEOFF, armed=True))
    assert state.mode is Mode.AUTO_LOITER and state.armed and text
    offboard = ModeState(mode=Mode.OFFBOARD, armed=True)
    assert on_takeoff_height(offboard) == (offboard, "")
