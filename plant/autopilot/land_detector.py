"""PX4's multicopter land detector, as a pure function of the estimated state and the thrust.

PX4 (``src/modules/land_detector/MulticopterLandDetector.cpp``) decides "landed" in three
stages, each true only after its condition has held for LNDMC_TRIG_TIME / 3 (a hysteresis on
the way to true only: any stage drops to false at once, so the vehicle is "in air" the moment
its thrust rises):

(each stage takes 3× that with a distance sensor, as on SIH: :attr:`LandDetectorParams.hysteresis_factor`)

1. **ground contact**: low thrust (≤ MPC_THR_MIN + 0.3 (MPC_THR_HOVER − MPC_THR_MIN)), no
   vertical movement (|v_z| ≤ LNDMC_Z_VEL_MAX, 2.5× that once "maybe landed") and no
   horizontal movement (|v_xy| ≤ LNDMC_XY_VEL_MAX);
2. **maybe landed**: minimal thrust — in a mode without climb-rate control (offboard attitude,
   what the flight-control service flies) that is ≤ MPC_MANTHR_MIN + 0.01 — no roll/pitch
   rotation (|ω_xy| ≤ LNDMC_ROT_MAX, 2.5× once maybe landed), and ground contact;
3. **landed**: maybe landed.

Disarmed, all three are true. The velocities are the *estimated* ones (what PX4's estimator
gives), so the plant feeds it ODOMETRY's values. Measured on PX4 SITL (docs/px4.md): thrust
0.05 after a descent → landed 2.2 s later; 0.1 never (above 0.09); in air at once on thrust.

Example::

    state = LandDetectorState()
    state = land_detector_step(state, LandDetectorInputs(t, armed, thrust, v_ned, rates))
    state.landed
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

__all__ = ["LandDetectorInputs", "LandDetectorParams", "LandDetectorState", "land_detector_step"]


@dataclass(frozen=True)
class LandDetectorParams:
    """PX4's parameters of the detector, their defaults (hover thrust: SIH's measured 0.49)."""

    trigger_time_s: float = 1.0  # LNDMC_TRIG_TIME: the three stages take a third each
    z_velocity_max: float = 0.5  # LNDMC_Z_VEL_MAX [m/s]
    xy_velocity_max: float = 1.5  # LNDMC_XY_VEL_MAX [m/s]
    rotation_max_deg: float = 20.0  # LNDMC_ROT_MAX [deg/s]
    thrust_min: float = 0.05  # MPC_THR_MIN
    manual_thrust_min: float = 0.08  # MPC_MANTHR_MIN
    hover_thrust: float = 0.49  # MPC_THR_HOVER (SIH's vehicle hovers at 0.49)
    # PX4 triples every stage while a distance sensor makes the height above ground observable
    # (``_set_hysteresis_factor(3)``); SIH's vehicle has one: landed 2.2 s after the thrust cut, measured
    hysteresis_factor: int = 3

    @property
    def low_thrust(self) -> float:
        return self.thrust_min + (self.hover_thrust - self.thrust_min) * 0.3

    @property
    def minimal_thrust(self) -> float:
        return self.manual_thrust_min + 0.01


@dataclass(frozen=True)
class LandDetectorInputs:
    """One sample: simulation time [s], armed, normalised thrust commanded, estimated NED velocity [m/s],
    body rates [rad/s] (roll, pitch, yaw: only roll and pitch count)."""

    t: float
    armed: bool
    thrust: float
    velocity_ned: tuple[float, float, float]
    body_rates: tuple[float, float, float]


@dataclass(frozen=True)
class LandDetectorState:
    """Each stage's state and since when its condition has held (None: it does not)."""

    ground_contact: bool = True
    maybe_landed: bool = True
    landed: bool = True
    contact_since: float | None = None
    maybe_since: float | None = None
    landed_since: float | None = None


def _hysteresis(
    state: bool, condition: bool, since: float | None, now: float, delay: float
) -> tuple[bool, float | None]:
    """PX4's systemlib::Hysteresis with a delay on false → true only."""
    if not condition:
        return False, None
    since = now if since is None else since
    return state or now - since >= delay, since


def land_detector_step(
    state: LandDetectorState, inputs: LandDetectorInputs, params: LandDetectorParams = LandDetectorParams()
) -> LandDetectorState:
    """The detector after one sample (call it at the estimator's rate)."""
    if not inputs.armed:
        return LandDetectorState()
    vx, vy, vz = inputs.velocity_ned
    z_limit = params.z_velocity_max * (2.5 if state.maybe_landed else 1.0)
    contact = inputs.thrust <= params.low_thrust and abs(vz) <= z_limit and math.hypot(vx, vy) <= params.xy_velocity_max
    rotation_limit = math.radians(params.rotation_max_deg) * (2.5 if state.maybe_landed else 1.0)
    stage = params.trigger_time_s / 3.0 * params.hysteresis_factor
    now = inputs.t
    ground_contact, contact_since = _hysteresis(state.ground_contact, contact, state.contact_since, now, stage)
    maybe = (
        inputs.thrust <= params.minimal_thrust
        and math.hypot(inputs.body_rates[0], inputs.body_rates[1]) <= rotation_limit
        and ground_contact
    )
    maybe_landed, maybe_since = _hysteresis(state.maybe_landed, maybe, state.maybe_since, now, stage)
    landed, landed_since = _hysteresis(state.landed, maybe_landed, state.landed_since, now, stage)
    return replace(
        state,
        ground_contact=ground_contact,
        maybe_landed=maybe_landed,
        landed=landed,
        contact_since=contact_since,
        maybe_since=maybe_since,
        landed_since=landed_since,
    )
