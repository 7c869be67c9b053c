"""The supervisor is the one path that switches a law: a ground station's PARAM_SET and the
guard's take-over both go through `Supervisor.step`, and both say so as events."""

from __future__ import annotations

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from fcservice.control.divergence import GuardLimits
from fcservice.control.laws import law_id
from fcservice.control.types import Reference, VehicleState
from fcservice.service.param_server import encode_int32, handle_param_message
from fcservice.service.params import ParamStore
from fcservice.service.supervisor import FALLBACK_LAW, GainsRefused, GuardTookOver, LawSwitched, Supervisor
from plant.frames import euler_to_quat

DT = 1 / 250
LEVEL = euler_to_quat([0.0, 0.0, 0.0])
HOVER = VehicleState(position=np.array([0.0, 0.0, 2.0]), velocity=np.zeros(3), quaternion=LEVEL, body_rates=np.zeros(3))
#: beyond the guard's body-rate limit about x
SPINNING = VehicleState(
    position=HOVER.position,
    velocity=np.zeros(3),
    quaternion=LEVEL,
    body_rates=np.array([2 * GuardLimits().body_rate, 0.0, 0.0]),
)
REFERENCE = Reference(position=np.array([0.0, 0.0, 2.0]))


def _param_set(store: ParamStore, name: str, value: float, mav_type: int = mavlink.MAV_PARAM_TYPE_INT32) -> ParamStore:
    """The store after a ground station's PARAM_SET, as the parameter server answers it."""
    encoded = encode_int32(int(value), "bytewise") if mav_type == mavlink.MAV_PARAM_TYPE_INT32 else value
    msg = mavlink.MAVLink_param_set_message(1, 191, name.encode(), encoded, mav_type)
    reply = handle_param_message(store, msg, flying=True)
    assert reply is not None
    return reply.store


def test_a_param_set_and_a_guard_take_over_switch_the_law_through_the_same_step():
    # GIVEN SOSMC in command, hovering
    store = ParamStore.defaults().with_value("FC_CTRL", law_id("sosmc"))
    supervisor = Supervisor(store)
    command, events = supervisor.step(0.0, HOVER, REFERENCE, store)
    assert supervisor.law == "sosmc" and events == () and np.all(np.isfinite(command.u))

    # WHEN a ground station sets FC_CTRL to FOBC
    store = _param_set(store, "FC_CTRL", law_id("fobc"))
    command, events = supervisor.step(DT, HOVER, REFERENCE, store)
    # THEN the next step switches, bumplessly, and says who asked
    assert events == (LawSwitched("fobc", "sosmc", "parameter"),) and supervisor.law == "fobc"
    assert command.diagnostics.law == "fobc"
    # AND the same store again changes nothing
    assert supervisor.step(2 * DT, HOVER, REFERENCE, store)[1] == ()

    # WHEN the vehicle spins beyond the guard's rate limit for the guard's window
    window_ticks = round(GuardLimits().window / DT)
    t = 3 * DT
    for _ in range(window_ticks):
        assert supervisor.step(t, SPINNING, REFERENCE, store)[1] == ()
        t += DT
    command, events = supervisor.step(t, SPINNING, REFERENCE, store)
    # THEN the guard hands the vehicle to PID this very tick, through the same switch
    (takeover,) = events
    assert isinstance(takeover, GuardTookOver) and takeover.law == "fobc" and takeover.fallback == FALLBACK_LAW
    assert takeover.verdict.kind == "rate" and takeover.fc_ctrl == law_id(FALLBACK_LAW)
    assert supervisor.law == FALLBACK_LAW and command.diagnostics.law == FALLBACK_LAW
    assert supervisor.fallbacks == [takeover]

    # WHEN the shell writes FC_CTRL = PID into the store (as it tells every peer)
    store = store.with_value("FC_CTRL", takeover.fc_ctrl)
    # THEN nothing switches again, and PID itself is never guarded
    for _ in range(2 * window_ticks):
        t += DT
        assert supervisor.step(t, SPINNING, REFERENCE, store)[1] == ()

    # WHEN the ground station asks for FOBC again: switched back, and the guard is armed again
    store = _param_set(store, "FC_CTRL", law_id("fobc"))
    t += DT
    assert supervisor.step(t, HOVER, REFERENCE, store)[1] == (LawSwitched("fobc", FALLBACK_LAW, "parameter"),)
    for _ in range(window_ticks + 1):
        t += DT
        _, events = supervisor.step(t, SPINNING, REFERENCE, store)
    assert [type(e) for e in events] == [GuardTookOver] and len(supervisor.fallbacks) == 2


def test_gains_the_law_refuses_are_an_event_and_the_law_flies_on():
    store = ParamStore.defaults().with_value("FC_CTRL", law_id("fobc"))
    supervisor = Supervisor(store)
    supervisor.step(0.0, HOVER, REFERENCE, store)
    # FOBC's order q must lie in (0, 1): 0 is inside the declared range but refused by the law
    store = _param_set(store, "FOBC_Q_XY", 0.0, mavlink.MAV_PARAM_TYPE_REAL32)
    command, events = supervisor.step(DT, HOVER, REFERENCE, store)
    (refused,) = events
    assert isinstance(refused, GainsRefused) and refused.law == "fobc"
    assert supervisor.law == "fobc" and supervisor.controller.gains.q[0] > 0 and np.all(np.isfinite(command.u))


def test_the_guard_switched_off_lets_a_law_fly_on():
    store = ParamStore.defaults().with_values({"FC_CTRL": law_id("sosmc"), "FC_GUARD_EN": 0})
    supervisor = Supervisor(store)
    for k in range(round(2 * GuardLimits().window / DT)):
        assert supervisor.step(k * DT, SPINNING, REFERENCE, store)[1] == ()
    assert supervisor.law == "sosmc"
