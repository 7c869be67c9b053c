"""The ``control`` task's work: one control step per new vehicle state, in the vehicle's time.

A step asks the phase for its reference (`fcservice.guidance.phases`), the supervisor for the
command (or, with ``--baseline``, the autopilot's own position controller for it), turns the
command into the profile's setpoint message through the one boundary (`fcservice.setpoint`),
sends it, and logs the tick's sample (`fcservice.flightlog`: FCTICK into the tlog, and MQTT).
No state within `RESEND_AFTER`: the last setpoint again, which keeps a lockstep plant stepping
and a real one in offboard. Wiring; the decisions are the supervisor's, the phase's, the profile's.
"""

from __future__ import annotations

import asyncio
import dataclasses
import math
import time
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import common as mavlink

from fcservice.control.cascade import FlightController
from fcservice.control.laws import law_id
from fcservice.control.types import ControlInputError, VehicleState
from fcservice.flightlog import AUTOPILOT_BASELINE_ID, encode_meta, encode_tick, tick_sample
from fcservice.guidance import phases
from fcservice.service.loop_timing import record_tick
from fcservice.service.supervisor import Event
from fcservice.setpoint import command_to_setpoint
from plant.frames import quat_to_euler

if TYPE_CHECKING:
    from fcservice.service.app import FlightService

__all__ = ["ControlLoop", "RESEND_AFTER"]

#: s wall without a new state: send the last setpoint again, so offboard (≥ 2 Hz) survives a
#: slow stream; longer than a lockstep plant's own fallback (0.2 s), so lockstep stays 1:1.
RESEND_AFTER = 0.3


class ControlLoop:
    """The control loop of the shell `service` (its link, phase, supervisor and store)."""

    def __init__(self, service: FlightService) -> None:
        self.service = service
        self.last_setpoint: Any = None  # the last setpoint message sent (sent again after RESEND_AFTER)
        self._last_sent_time: float | None = None  # vehicle time of the last setpoint sent (`_report_gap`)
        self.skipped_ticks = 0
        self._new_state = asyncio.Event()
        self._t0 = 0.0  # vehicle time of scenario time 0
        self._log_until = math.inf  # scenario time after which no FCTICK is written
        self._rate_said = False

    def wake(self) -> None:
        """A new state (or a loss, after which the loop sends nothing)."""
        self._new_state.set()

    async def run(self) -> None:
        """The ``control`` task: a step per new state; the last setpoint again after `RESEND_AFTER`."""
        service = self.service
        assert service.link is not None
        while True:
            try:
                async with asyncio.timeout(RESEND_AFTER):
                    await self._new_state.wait()
            except TimeoutError:
                if service.output_enabled and self.last_setpoint is not None and not service.lost:
                    service.link.send(self.last_setpoint)
                    self._last_sent_time = service.status.state_time
                continue
            self._new_state.clear()
            if not service.output_enabled or service.lost or service.status.state is None:
                continue
            self.tick(service.status.state, service.status.state_time)

    def _report_gap(self, t: float) -> None:
        """Setpoints resuming after a gap (this process stalled or paused, or the flow restarted
        after a link loss) longer than the vehicle's setpoint-loss time-out: its failsafe flew
        the vehicle meanwhile, which the user is told (the vehicle itself may say nothing:
        ArduCopter's GUID_TIMEOUT sends no STATUSTEXT)."""
        profile = self.service.profile
        timeout = profile.setpoint_timeout if profile is not None else None
        if profile is None or timeout is None or self._last_sent_time is None or t - self._last_sent_time <= timeout:
            return
        self.service.event(
            f"setpoints stopped for {t - self._last_sent_time:.1f} s of vehicle time "
            f"(from {self._last_sent_time:.2f} s), longer than the vehicle's setpoint-loss time-out "
            f"({timeout:g} s): {profile.setpoint_failsafe} meanwhile",
            mavlink.MAV_SEVERITY_WARNING,
        )

    def tick(self, state: VehicleState, t: float) -> None:
        """One control step on the vehicle's state at vehicle time `t`: the setpoint sent, the
        tick logged (FCTICK) and published, the supervisor's events told."""
        service = self.service
        link, profile, supervisor, store, phase = (
            service.link,
            service.profile,
            service.supervisor,
            service.store,
            service.phase,
        )
        assert link is not None
        assert profile is not None  # output is enabled only once the vehicle's profile is known
        reference = phases.phase_reference(phase, t)
        target = service.status.target
        started = time.perf_counter()
        events: tuple[Event, ...] = ()
        command = setpoint = None
        if reference is None or supervisor is None:
            yaw = phase.yaw if isinstance(phase, phases.Idle) else 0.0
            message = profile.idle_message(link.mav, int(store["FC_OUTPUT"]) == 1, yaw, target, t)
        elif service.options.baseline is not None:
            # the autopilot's own position controller flies the reference (no law runs; the
            # supervisor only marks that the vehicle is being flown)
            message = profile.position_target_message(link.mav, reference, target, t)
        else:
            try:
                command, events = supervisor.step(t, state, reference, store)
            except ControlInputError as exc:
                self.skipped_ticks += 1
                if self.skipped_ticks == 1 or self.skipped_ticks % 1000 == 0:
                    service.event(f"control step skipped ({self.skipped_ticks}): {exc}")
                return
            setpoint = command_to_setpoint(
                command, supervisor.vehicle, (float(store["FC_THR_MIN"]), float(store["FC_THR_MAX"]))
            )
            message = profile.setpoint_message(link.mav, setpoint, target, t)
        compute_time = time.perf_counter() - started
        if message is not None:  # None: the profile sends nothing now (the autopilot's own take-off flies)
            self._report_gap(t)
            link.send(message)
        self._last_sent_time = None if message is None else t
        self.last_setpoint = message
        service.timing = record_tick(service.timing, t, time.monotonic(), compute_time)
        if supervisor is not None:
            self._check_state_rate(supervisor.controller)
        sample = None
        flown = setpoint is not None or (
            service.options.baseline is not None and reference is not None and supervisor is not None
        )
        if (
            flown
            and service.scenario_time is not None
            and isinstance(phase, (phases.Flying, phases.Hold, phases.Transit))
            and t - self._t0 < self._log_until - 1e-9
        ):
            tlog = service.files.tlog
            assert tlog is not None and supervisor is not None and reference is not None
            service.scenario_time = t - self._t0
            sample = tick_sample(
                service.scenario_time,
                self.controller_id,
                state.position,
                quat_to_euler(state.quaternion),
                reference,
                command,
                setpoint is not None and setpoint.clipped,
                compute_time,
            )
            tlog.write(encode_tick(link.mav, sample).pack(link.mav))
        if service.telemetry is not None:
            service.telemetry.tick(service, state, reference, command, sample)
        if events:
            service.on_supervisor_events(events)

    @property
    def controller_id(self) -> int:
        """The FCTICK id of what flies the vehicle now: the law's, or the autopilot's own."""
        if self.service.options.baseline is not None:
            return AUTOPILOT_BASELINE_ID
        assert self.service.supervisor is not None
        return law_id(self.service.supervisor.law)

    @property
    def label(self) -> str:
        """What flies the vehicle now, for the console: "law NNFOBC" or "baseline autopilot"."""
        baseline = self.service.options.baseline
        if baseline is not None:
            return f"baseline {baseline} (its own position controller)"
        assert self.service.supervisor is not None
        return f"law {self.service.supervisor.law.upper()}"

    def _check_state_rate(self, controller: FlightController) -> None:
        """Say once per run when the laws' states come slower than FC_RATE_HZ (the controller's
        own judgement, on the states' timestamps; the laws integrate the actual interval)."""
        if self._rate_said or not controller.rate_below_nominal:
            return
        self._rate_said = True
        rate = int(self.service.store["FC_RATE_HZ"])
        self.service.event(
            f"the vehicle's state comes slower than FC_RATE_HZ = {rate} Hz "
            f"({controller.achieved_rate_hz:.0f} Hz, the mean of the latest intervals): the laws fly "
            f"on the actual interval, with less bandwidth than tuned for",
            mavlink.MAV_SEVERITY_WARNING,
        )

    def restart_timing(self) -> None:
        """A fresh attempt of the flow: the loop's timing at FC_RATE_HZ, no state yet."""
        service = self.service
        service.timing = dataclasses.replace(
            service.timing, nominal_period=1.0 / int(service.store["FC_RATE_HZ"]), last_state_time=None
        )

    def start_scenario_time(self, index: int, log_until: float) -> float:
        """Scenario time 0 now (FCMETA into the tlog); returns its vehicle time."""
        service = self.service
        link, tlog, store = service.link, service.files.tlog, service.store
        assert link is not None and tlog is not None
        self._t0, self._log_until, service.scenario_time = service.status.state_time, log_until, 0.0
        tlog.write(
            encode_meta(
                link.mav, index, int(store["FC_OUTPUT"]), int(store["FC_PRESET"]), float(store["FC_RATE_HZ"])
            ).pack(link.mav)
        )
        return self._t0
