"""PID: PX4's P → PID cascade per subsystem, U through the nominal model."""

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from support.siso_loop import DT, SINE, SINE_INERTIA, STEP, STEP_INERTIA, random_inputs, simulate, stack_gains

from fcservice.control import pid
from fcservice.control.subsystems import SubsystemInputs, nominal_model
from fcservice.control.vehicle import NominalVehicle


def _gains(**overrides):
    values = dict(
        k_outer=2.0, inner_limit=5.0, k_p=3.0, k_i=1.5, k_d=0.2, integral_limit=4.0, output_limit=50.0, d_cutoff_hz=20.0
    )
    values.update(overrides)
    return pid.Gains(**values)


def _inputs(**overrides):
    values = dict(x1=[0.3], x2=[-0.5], yd=[1.0], yd_dot=[0.25], yd_ddot=[-0.4], f_nominal=[1.2], g_nominal=[30.0])
    values.update(overrides)
    return SubsystemInputs(**values)


def test_step_is_the_cascade_by_hand():
    gains = _gains().select([4])
    state = pid.State(integral=np.array([0.5]), previous_x2=np.array([-0.45]), x2_rate=np.array([1.0]))
    new_state, u, diagnostics = pid.step(gains, state, _inputs(), DT)
    setpoint = 2.0 * 0.7 + 0.25
    error = setpoint - (-0.5)
    smoothing = DT / (DT + 1 / (2 * np.pi * 20.0))
    x2_rate = 1.0 + smoothing * ((-0.5 + 0.45) / DT - 1.0)
    accel = 3.0 * error + 0.5 - 0.2 * x2_rate + (-0.4)
    assert u[0] == pytest.approx((accel - 1.2) / 30.0, rel=1e-12)
    assert new_state.integral[0] == pytest.approx(0.5 + 1.5 * error * DT)
    assert new_state.x2_rate[0] == pytest.approx(x2_rate)
    assert not diagnostics.output_clipped[0] and not diagnostics.inner_clipped[0]


def test_limits_and_anti_windup():
    gains = _gains(output_limit=1.0, inner_limit=0.5).select([0])
    state = pid.State(integral=np.array([0.9]), previous_x2=np.array([-0.5]), x2_rate=np.zeros(1))
    new_state, u, diagnostics = pid.step(gains, state, _inputs(), DT)
    # the setpoint 2·0.7 + 0.25 is clipped to 0.5; the output to +1; the integrator, which would
    # push further up, is frozen
    assert diagnostics.inner_clipped[0] and diagnostics.output_clipped[0]
    assert u[0] == pytest.approx((1.0 - 1.2) / 30.0)
    assert new_state.integral[0] == 0.9
    # integrating away from the limit is allowed while the output is still clipped
    wound_up = pid.State(integral=np.array([3.9]), previous_x2=np.array([-0.3]), x2_rate=np.zeros(1))
    unwound, _, diagnostics = pid.step(gains, wound_up, _inputs(yd=[-1.0], x2=[-0.3]), DT)
    assert diagnostics.output_clipped[0]
    assert unwound.integral[0] == pytest.approx(3.9 + 1.5 * (-0.5 + 0.3) * DT)
    # and |I| never exceeds integral_limit
    big_i = _gains(integral_limit=0.95, output_limit=100.0).select([0])
    near_limit = pid.State(integral=np.array([0.945]), previous_x2=np.array([-0.5]), x2_rate=np.zeros(1))
    wound, _, _ = pid.step(big_i, near_limit, _inputs(), DT)
    assert wound.integral[0] == pytest.approx(0.95)


def test_bounds_from_the_caller_replace_the_output_limit():
    """The cascade's torque limit arrives as bounds on U: the acceleration is clipped to
    F + G·bounds instead of ±output_limit, and the integrator is frozen there as before."""
    gains = _gains(output_limit=1.0, inner_limit=0.5).select([0])
    state = pid.State(integral=np.array([0.9]), previous_x2=np.array([-0.5]), x2_rate=np.zeros(1))
    bounded = replace(_inputs(), u_lower=np.array([-np.inf]), u_upper=np.array([(1.5 - 1.2) / 30.0]))
    new_state, u, diagnostics = pid.step(gains, state, bounded, DT)
    assert u[0] == pytest.approx((1.5 - 1.2) / 30.0)  # beyond ±output_limit: the bound rules
    assert diagnostics.output_clipped[0] and new_state.integral[0] == 0.9


def test_its_torque_box_is_the_output_limit_in_torque():
    vehicle = NominalVehicle()
    box = pid.torque_limit(pid.Gains.tuned().select([3, 4, 5]), vehicle)
    np.testing.assert_allclose(box, np.minimum(pid.Gains.tuned().output_limit[3:] * vehicle.inertia,
                                               vehicle.torque_max))


def test_bumpless_start_gives_the_previous_command():
    rng = np.random.default_rng(3)
    gains = pid.Gains.tuned()
    vehicle = NominalVehicle()
    x1, x2 = rng.normal(0, 0.2, (5, 6)), rng.normal(0, 0.2, (5, 6))
    f, g = nominal_model(vehicle, x1, x2)
    inputs = SubsystemInputs(x1, x2, x1 + rng.normal(0, 0.05, (5, 6)), np.zeros((5, 6)), np.zeros((5, 6)), f, g)
    hover = np.array([0.0, 0.0, vehicle.hover_thrust, 0.0, 0.0, 0.0])
    previous_u = hover + rng.normal(0, 0.02, (5, 6))
    _, u, _ = pid.step(gains, pid.initial_state(gains, inputs, previous_u), inputs, DT)
    np.testing.assert_allclose(u, previous_u, rtol=1e-9, atol=1e-9)


def test_hover_needs_no_integrator():
    """z on the reference: a_d = 0, U_z = (0 − F_z)/G_z = m g / (cos φ cos θ)."""
    vehicle = NominalVehicle()
    x1 = np.array([0.0, 0.0, 2.0, 0.1, -0.2, 0.3])
    f, g = nominal_model(vehicle, x1, np.zeros(6))
    inputs = SubsystemInputs(x1, np.zeros(6), x1, np.zeros(6), np.zeros(6), f, g)
    gains = pid.Gains.thesis()
    state = pid.State(np.zeros(6), np.zeros(6), np.zeros(6))
    _, u, _ = pid.step(gains, state, inputs, DT)
    assert u[2] == pytest.approx(vehicle.hover_thrust / (np.cos(0.1) * np.cos(0.2)))
    np.testing.assert_allclose(np.delete(u, 2), 0.0, atol=1e-12)


def test_thesis_preset_is_px4_defaults_scaled_to_this_vehicle():
    gains = pid.Gains.thesis()
    vehicle = NominalVehicle()
    scale = vehicle.torque_max / vehicle.inertia  # [152.1, 152.1, 18.5] rad/s² per unit torque
    np.testing.assert_allclose(gains.k_outer, [0.95, 0.95, 1.0, 6.5, 6.5, 2.8])
    np.testing.assert_allclose(gains.k_p[3:], np.array([0.15, 0.15, 0.2]) * scale)
    np.testing.assert_allclose(gains.k_i[:3], [0.4, 0.4, 2.0])
    np.testing.assert_allclose(gains.integral_limit[3:], 0.3 * scale)
    assert gains.inner_limit[3] == pytest.approx(np.radians(220.0))
    with pytest.raises(ValueError, match="k_p"):
        replace(gains, k_p=0.0)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), scale=st.sampled_from([1e-6, 1.0, 1e3, 1e6]), tuned=st.booleans())
def test_finite_inputs_give_finite_outputs(seed, scale, tuned):
    rng = np.random.default_rng(seed)
    gains = pid.Gains.tuned() if tuned else pid.Gains.thesis()
    state = pid.initial_state(gains, random_inputs(rng, (2, 6), scale), rng.normal(size=(2, 6)))
    for _ in range(5):
        state, u, _ = pid.step(gains, state, random_inputs(rng, (2, 6), scale), DT)
        assert np.all(np.isfinite(u)) and np.all(np.isfinite(state.integral)) and np.all(np.isfinite(state.x2_rate))
        assert np.all(np.abs(state.integral) <= gains.integral_limit)


@pytest.fixture(scope="module")
def runs():
    cases = [STEP, SINE, STEP_INERTIA, SINE_INERTIA]
    thesis, tuned = pid.Gains.thesis(), pid.Gains.tuned()
    run = simulate(pid, stack_gains(*[thesis] * 4, *[tuned] * 4), cases * 2)
    return {"thesis": run.batch(slice(0, 4)), "tuned": run.batch(slice(4, 8))}


@pytest.mark.parametrize("preset", ["thesis", "tuned"])
def test_presets_track_the_chapter_iii_cases(runs, preset):
    """Both presets are stable at 250 Hz. Measured roll RMSE after 10 s, thesis / tuned:
    step 0.0056 / 0.0032, sine 0.011 / 0.0068 rad; yaw 2–10 times worse (less authority)."""
    run = runs[preset]
    assert not np.any(run.diverged)
    rmse = run.rmse(t_from=10.0)
    assert np.all(rmse[:, :2] < 0.02) and np.all(rmse[:, 2] < 0.25)
    final = run.t >= 44.0  # after the disturbance window, the integrator has removed it
    assert np.all(np.abs(run.y[final][:, [0, 2], :2] - 1.0) < 0.01)  # roll, pitch on both step cases


def test_tuned_tracks_better_than_px4_defaults(runs):
    assert np.all(runs["tuned"].rmse(t_from=10.0)[:, :2] < runs["thesis"].rmse(t_from=10.0)[:, :2])
