"""The divergence detector: each reason triggers (after its window where it has one), a clean
tuned flight does not, the adaptive bounds are the laws' own, and the immediate take-over."""

from __future__ import annotations

import math
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

import fcservice.evaluation.sim as sim
from fcservice.control import afcn_csosmc, afnn_dbc, nnfobc
from fcservice.control.cascade import FlightController
from fcservice.control.divergence import DivergenceGuard, GuardLimits, GuardLimitsError, GuardState, bounds_for, check
from fcservice.control.laws import LAWS, preset_gains
from fcservice.control.subsystems import SubsystemInputs
from fcservice.control.types import Reference, VehicleState
from fcservice.control.vehicle import NominalVehicle
from plant.frames import euler_to_quat

VEHICLE = NominalVehicle()
LIMITS = GuardLimits()
DT = 1 / 250
REFERENCE = np.array([0.0, 0.0, 2.0])


def state_at(position=(0.0, 0.0, 2.0), euler=(0.0, 0.0, 0.0), body_rates=(0.0, 0.0, 0.0)) -> VehicleState:
    return VehicleState(position=position, velocity=np.zeros(3), quaternion=euler_to_quat(euler),
                        body_rates=body_rates)


def hover_command(law: str = "nnfobc", output: str = "torque"):
    fc = FlightController(law=law, output=output)
    return fc, fc.update(0.0, state_at(), Reference(position=REFERENCE))


def run(command, states, bounds=None, limits=LIMITS, reference=REFERENCE):
    """The detector over successive ticks; (tick index, verdict) of the first verdict, or None."""
    bounds = bounds or bounds_for(VEHICLE, preset_gains("nnfobc", "tuned"))
    guard = GuardState()
    for k, state in enumerate(states):
        cmd = command(k) if callable(command) else command
        guard, verdict = check(limits, bounds, guard, k * DT, state, cmd, reference)
        if verdict is not None:
            return k, verdict
    return None


def ticks(seconds: float) -> int:
    return int(round(seconds / DT))


def test_a_hovering_vehicle_is_not_diverging():
    _, cmd = hover_command()
    assert run(cmd, [state_at()] * ticks(2.0)) is None


@pytest.mark.parametrize("field", ["u", "thrust", "torque", "attitude_reference"])
def test_a_non_finite_command_is_a_verdict_at_once(field):
    _, cmd = hover_command()
    value = np.array(getattr(cmd, field), dtype=float)
    value.flat[0] = np.nan if field != "torque" else np.inf
    k, verdict = run(replace(cmd, **{field: value}), [state_at()])
    assert k == 0 and verdict.kind == "non-finite"


def test_a_non_finite_state_is_a_verdict_at_once():
    # a caller that did not validate its state through VehicleState
    _, cmd = hover_command()
    raw = SimpleNamespace(position=np.array([0.0, np.nan, 2.0]), velocity=np.zeros(3),
                          quaternion=np.array([1.0, 0, 0, 0]), body_rates=np.zeros(3))
    k, verdict = run(cmd, [raw])
    assert k == 0 and verdict.kind == "non-finite" and "position" in verdict.reason


def test_a_runaway_command_is_a_verdict_after_its_window_and_names_the_axis():
    _, cmd = hover_command()
    authority = bounds_for(VEHICLE, None).authority
    u = cmd.u.copy()
    u[3] = 1.1 * LIMITS.command_factor * authority[3]  # roll: far beyond the torque the rotors give
    k, verdict = run(replace(cmd, u=u), [state_at()] * ticks(1.0))
    assert k == ticks(LIMITS.window)
    assert verdict.kind == "command" and verdict.axis == "roll"
    assert verdict.value == pytest.approx(u[3]) and verdict.limit == pytest.approx(LIMITS.command_factor * authority[3])
    assert verdict.reason.startswith("|U_roll|")


def test_a_runaway_that_stops_inside_its_window_starts_the_window_again():
    _, cmd = hover_command()
    bad = replace(cmd, u=cmd.u * 0 + 1e4)
    half = ticks(LIMITS.window) - 2
    commands = [bad] * half + [cmd] + [bad] * half + [cmd]
    assert run(lambda k: commands[k], [state_at()] * len(commands)) is None


def test_a_saturated_command_is_no_runaway_nor_is_a_virtual_x_y_input_of_any_size():
    _, cmd = hover_command()
    authority = bounds_for(VEHICLE, None).authority
    # thrust and torques twice what the rotors give (saturated, as tuned laws briefly are), and
    # U_x, U_y of 1000 N: II.29 clips the tilt they ask for, so nothing flown runs away
    saturated = replace(cmd, u=np.where(np.isfinite(authority), 2.0 * authority, 1000.0))
    assert run(saturated, [state_at()] * ticks(1.0)) is None


def test_a_vehicle_tilted_beyond_the_limit_is_a_verdict_after_the_window():
    _, cmd = hover_command()
    k, verdict = run(cmd, [state_at(euler=(math.radians(70), math.radians(35), 0.3))] * ticks(1.0))
    assert k == ticks(LIMITS.window) and verdict.kind == "tilt"
    tilt = math.acos(math.cos(math.radians(70)) * math.cos(math.radians(35)))  # cos tilt = cos φ cos θ
    assert verdict.value == pytest.approx(math.degrees(tilt))
    assert run(cmd, [state_at(euler=(math.radians(65), 0.0, 0.0))] * ticks(1.0)) is None  # within 70°


def test_spinning_body_rates_are_a_verdict_after_the_window():
    _, cmd = hover_command()
    k, verdict = run(cmd, [state_at(body_rates=(0.0, -15.0, 0.0))] * ticks(1.0))
    assert k == ticks(LIMITS.window) and verdict.kind == "rate" and verdict.axis == "y"


def test_a_position_error_is_a_verdict_after_its_longer_window_and_not_on_the_rig():
    _, cmd = hover_command()
    far = [state_at(position=(4.0, 2.0, 2.0))] * ticks(2.0)  # 4.5 m off
    k, verdict = run(cmd, far)
    assert k == ticks(LIMITS.position_window) and verdict.kind == "position"
    assert verdict.value == pytest.approx(math.hypot(4.0, 2.0))
    assert run(cmd, far, reference=None) is None


def test_an_adaptive_norm_beyond_its_law_bound_is_a_verdict_at_once():
    _, cmd = hover_command()
    bounds = bounds_for(VEHICLE, preset_gains("nnfobc", "tuned"))
    norm = bounds.adaptive.copy()
    assert run(replace(cmd, diagnostics=replace(cmd.diagnostics, adaptive_norm=norm)), [state_at()], bounds) is None
    norm[4] *= 1.01
    k, verdict = run(replace(cmd, diagnostics=replace(cmd.diagnostics, adaptive_norm=norm)), [state_at()], bounds)
    assert k == 0 and verdict.kind == "adaptive" and verdict.axis == "pitch"


def test_a_law_without_a_bound_is_held_to_the_ceiling():
    bounds = bounds_for(VEHICLE, preset_gains("afcn_csosmc", "thesis"))
    assert np.all(np.isinf(bounds.adaptive))
    _, cmd = hover_command("afcn_csosmc")
    norm = np.full(6, 2 * LIMITS.adaptive_norm_max)
    k, verdict = run(replace(cmd, diagnostics=replace(cmd.diagnostics, adaptive_norm=norm)), [state_at()], bounds)
    assert verdict.kind == "adaptive" and verdict.limit == LIMITS.adaptive_norm_max


@pytest.mark.parametrize("module", [nnfobc, afnn_dbc, afcn_csosmc])
def test_the_adaptive_norm_reaches_but_never_exceeds_the_bound_the_detector_assumes(module):
    # GIVEN a large, persistent tracking error that drives every adaptation to its projection
    gains = module.Gains.tuned()
    bound = bounds_for(VEHICLE, gains).adaptive
    rng = np.random.default_rng(3)
    n = 6
    inputs = SubsystemInputs(x1=np.zeros(n), x2=np.zeros(n), yd=np.zeros(n), yd_dot=np.zeros(n),
                             yd_ddot=np.zeros(n), f_nominal=np.zeros(n), g_nominal=np.full(n, 10.0))
    law = module.initial_state(gains, inputs, np.zeros(n))
    worst = np.zeros(n)
    for _ in range(3000):
        noisy = replace(inputs, x1=rng.normal(0, 2, n), x2=rng.normal(0, 20, n), yd=rng.normal(0, 2, n))
        law, _, diagnostics = module.step(gains, law, noisy, DT)
        worst = np.maximum(worst, diagnostics.adaptive_norm)
    assert np.all(worst <= bound * (1 + LIMITS.adaptive_margin))
    assert np.any(worst > 0.5 * bound)  # the bound is the projection's, not a loose one


def test_limits_must_be_positive_numbers():
    with pytest.raises(GuardLimitsError, match="tilt"):
        GuardLimits(tilt=-1.0)
    with pytest.raises(GuardLimitsError, match="body_rate"):
        GuardLimits(body_rate=math.nan)
    GuardLimits(window=0.0)  # a window of 0: at once


def test_the_immediate_take_over_drops_the_old_law_and_starts_from_the_command_given():
    fc, _ = hover_command("bc")
    good = fc.state.u.copy()
    fc.update(DT, state_at(), Reference(position=REFERENCE))
    fc.switch("pid", immediate=True, previous_u=good)
    assert fc.state.transfer is None and fc.state.attitude_filter is None
    cmd = fc.update(2 * DT, state_at(), Reference(position=REFERENCE))
    assert np.all(cmd.diagnostics.switch_offset == 0.0)  # no fade from the law left
    assert cmd.thrust == pytest.approx(VEHICLE.hover_thrust, rel=1e-3)
    with pytest.raises(ValueError, match="previous_u"):
        fc.switch("bc", immediate=True, previous_u=[np.nan] * 6)


class _Watched(FlightController):
    """FlightController with the detector on every update (the verdicts kept on the class)."""

    verdicts: list = []

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._bounds = bounds_for(self.config.vehicle, self.gains)
        self._guard = GuardState()

    def update(self, t, state, reference):
        command = super().update(t, state, reference)
        self._guard, verdict = check(LIMITS, self._bounds, self._guard, t, state, command, reference.position)
        if verdict is not None:
            _Watched.verdicts.append((self.law, verdict))
        return command


@pytest.mark.parametrize("output", ["attitude", "torque"])
def test_no_tuned_law_is_found_diverging_in_the_eight(monkeypatch, output):
    # The first 6 s of the eight: its 2 m initial error (the largest of the chapter IV starts)
    # and its first fast turn; docs/robustness.md has the full 60 s of every iv-* scenario.
    monkeypatch.setattr(sim, "FlightController", _Watched)
    monkeypatch.setattr(_Watched, "verdicts", [])
    for law in LAWS:
        log = sim.simulate("iv-eight", law, output=output, duration=6.0)
        assert not log.meta["diverged"], law
    assert _Watched.verdicts == []


def test_the_library_guard_rearms_on_a_switch_and_keeps_the_last_good_command():
    # GIVEN a DivergenceGuard beside a controller (what the service's supervisor keeps)
    fc, cmd = hover_command()
    guard = DivergenceGuard()
    reference = Reference(position=REFERENCE)
    tilted = state_at(euler=(math.radians(80.0), 0.0, 0.0))
    # WHEN the vehicle hovers, THEN no verdict and the hover command is the good one
    assert guard.check(fc.config, 0.0, state_at(), reference, cmd) is None
    assert np.array_equal(guard.good_u, cmd.u)
    # WHEN it stays tilted beyond the limit for the window, THEN a tilt verdict
    verdicts = [guard.check(fc.config, k * DT, tilted, reference, cmd) for k in range(1, ticks(0.3))]
    assert verdicts[-1] is not None and verdicts[-1].kind == "tilt"
    # WHEN the law is switched (again NNFOBC: a new configuration), THEN the guard starts again
    fc.switch("nnfobc")
    assert guard.check(fc.config, 1.0, tilted, reference, cmd) is None
    assert guard.good_u is None
    # and with its limits off it never answers
    assert DivergenceGuard(None).check(fc.config, 0.0, tilted, reference, cmd) is None
