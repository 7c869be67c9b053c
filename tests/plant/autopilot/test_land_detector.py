"""PX4's land detector: its three stages, their timing, and what keeps a vehicle "in air"."""

from __future__ import annotations

import pytest

from plant.autopilot.land_detector import LandDetectorInputs, LandDetectorParams, LandDetectorState, land_detector_step

PARAMS = LandDetectorParams()
STAGE = PARAMS.trigger_time_s / 3.0 * PARAMS.hysteresis_factor
STEP = 0.008


def _run(state: LandDetectorState, start: float, seconds: float, thrust: float, vz: float = 0.0,
         armed: bool = True, roll_rate: float = 0.0) -> tuple[LandDetectorState, float | None]:
    """Step at the estimator's cycle; the state after, and when it first said landed (None: never)."""
    landed_at = None
    t = start
    while t < start + seconds - 1e-9:
        t += STEP
        state = land_detector_step(state, LandDetectorInputs(t, armed, thrust, (0.0, 0.0, vz), (roll_rate, 0.0, 0.0)))
        if state.landed and landed_at is None:
            landed_at = t
    return state, landed_at


def test_disarmed_is_landed() -> None:
    state, _ = _run(LandDetectorState(landed=False, maybe_landed=False, ground_contact=False), 0.0, STEP,
                    thrust=0.5, vz=-3.0, armed=False)
    assert state.landed


def test_thrust_is_in_air_at_once_and_minimal_thrust_lands_after_the_three_stages() -> None:
    state, _ = _run(LandDetectorState(), 0.0, 0.1, thrust=0.4)
    assert not state.landed and not state.ground_contact
    state, landed_at = _run(state, 0.1, 4 * STAGE, thrust=0.05)
    assert landed_at is not None
    assert landed_at - 0.1 == pytest.approx(3 * STAGE, abs=3 * STEP)


@pytest.mark.parametrize(("thrust", "vz", "roll_rate"), [
    (0.1, 0.0, 0.0),                 # above the minimal thrust (MPC_MANTHR_MIN + 0.01 = 0.09)
    (0.05, 0.8, 0.0),                # still moving down
    (0.05, 0.0, 1.0),                # rolling
])
def test_no_landing_while_any_condition_fails(thrust: float, vz: float, roll_rate: float) -> None:
    state, _ = _run(LandDetectorState(), 0.0, 0.1, thrust=0.4)
    state, landed_at = _run(state, 0.1, 10.0, thrust=thrust, vz=vz, roll_rate=roll_rate)
    assert landed_at is None


def test_ground_contact_at_low_thrust_already_shortens_the_landing_by_its_stage() -> None:
    state, _ = _run(LandDetectorState(), 0.0, 0.1, thrust=0.4)
    low = (PARAMS.low_thrust + PARAMS.minimal_thrust) / 2   # ground contact, but not minimal
    state, landed_at = _run(state, 0.1, 2 * STAGE, thrust=low)
    assert state.ground_contact and landed_at is None
    start = 0.1 + 2 * STAGE
    state, landed_at = _run(state, start, 3 * STAGE, thrust=0.05)
    assert landed_at is not None and landed_at - start == pytest.approx(2 * STAGE, abs=3 * STEP)
