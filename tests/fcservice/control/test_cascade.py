"""The cascade and the public API: FlightController's entry checks, outputs, batch and reset."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fcservice.control import bc, sosmc
from fcservice.control.cascade import FlightController, warm_up
from fcservice.control.laws import LAWS, UnknownLawError
from fcservice.control.subsystems import SubsystemInputs
from fcservice.control.types import Command, ControlInputError, Reference, VehicleState
from fcservice.control.vehicle import NominalVehicle
from plant.frames import euler_to_quat, quat_to_euler

VEHICLE = NominalVehicle()


def hovering(position=(0.0, 0.0, 2.0), euler=(0.0, 0.0, 0.0), velocity=(0.0, 0.0, 0.0)) -> VehicleState:
    return VehicleState(position=position, velocity=velocity, quaternion=euler_to_quat(euler), body_rates=np.zeros(3))


def test_hover_in_attitude_output_asks_for_the_weight_and_a_level_attitude():
    fc = FlightController(law="bc", output="attitude")
    cmd = fc.update(0.0, hovering(), Reference(position=(0.0, 0.0, 2.0), yaw=0.0))
    assert isinstance(cmd, Command)
    assert cmd.thrust == pytest.approx(VEHICLE.hover_thrust)
    assert cmd.attitude == pytest.approx([1.0, 0.0, 0.0, 0.0])
    assert cmd.body_rates == pytest.approx(np.zeros(3))
    assert cmd.torque is None
    assert cmd.u.shape == (6,) and cmd.attitude_reference.shape == (3,)
    assert cmd.diagnostics.law == "bc" and cmd.diagnostics.preset == "tuned"


def test_a_reference_north_tilts_the_thrust_north_in_both_outputs():
    # GIVEN the vehicle 1 m south of its reference (NWU: +x is north)
    reference = Reference(position=(1.0, 0.0, 2.0))
    attitude_fc = FlightController(law="bc", output="attitude")
    torque_fc = FlightController(law="bc", output="torque")
    for k in range(25):
        a = attitude_fc.update(k / 250, hovering(), reference)
        b = torque_fc.update(k / 250, hovering(), reference)
    # THEN U_x > 0, pitch_d > 0 (nose down tilts thrust to +x in FLU/NWU), and a positive pitch torque
    assert a.u[0] > 0.0 and quat_to_euler(a.attitude)[1] > 0.0
    assert b.attitude_reference[1] > 0.0 and b.torque[1] > 0.0 and b.attitude is None


def test_yaw_error_is_wrapped_so_the_vehicle_turns_the_short_way():
    # GIVEN yaw 3.0 rad and a reference of -3.0 rad: the short way is +0.28 rad, not -6.0
    fc = FlightController(law="bc", output="torque")
    cmd = fc.update(0.0, hovering(euler=(0.0, 0.0, 3.0)), Reference(position=(0.0, 0.0, 2.0), yaw=-3.0))
    assert cmd.torque[2] > 0.0
    assert cmd.u[5] == pytest.approx(
        bc.step(bc.Gains.tuned().select("yaw"), bc.State(), _yaw_inputs(3.0, 3.0 + (2 * np.pi - 6.0)), 0.004)[1][0]
    )


def _yaw_inputs(psi, psi_d):
    one = lambda v: np.array([v])  # noqa: E731
    return SubsystemInputs(one(psi), one(0.0), one(psi_d), one(0.0), one(0.0), one(0.0), one(1.0 / VEHICLE.izz))


def test_attitude_only_reference_runs_the_attitude_laws_with_the_weight_as_thrust():
    fc = FlightController(law="bc", output="attitude")
    cmd = fc.update(0.0, hovering(), Reference(attitude=(0.1, 0.0, 0.0)))
    assert cmd.torque is not None and cmd.torque[0] > 0.0
    assert cmd.thrust == pytest.approx(VEHICLE.hover_thrust)
    assert cmd.attitude_reference == pytest.approx([0.1, 0.0, 0.0])


def test_a_batch_of_vehicles_gives_what_each_gets_alone():
    positions = np.array([[0.0, 0.0, 2.0], [0.5, -0.3, 1.5], [-1.0, 0.2, 2.5]])
    references = np.array([[1.0, 0.0, 2.0], [0.0, 0.0, 2.0], [0.0, 1.0, 3.0]])
    batch = FlightController(law="nnfobc", output="torque")
    singles = [FlightController(law="nnfobc", output="torque") for _ in positions]
    for k in range(5):
        state = VehicleState(positions, np.zeros((3, 3)), np.tile([1.0, 0, 0, 0], (3, 1)), np.zeros((3, 3)))
        cmd = batch.update(k / 250, state, Reference(position=references, yaw=np.zeros(3)))
        for i, fc in enumerate(singles):
            one = fc.update(k / 250, hovering(position=positions[i]), Reference(position=references[i]))
            assert cmd.torque[i] == pytest.approx(one.torque)
            assert cmd.thrust[i] == pytest.approx(one.thrust)
    with pytest.raises(ControlInputError, match="batch shape"):
        batch.update(1.0, hovering(), Reference(position=(0.0, 0.0, 2.0)))


@pytest.mark.parametrize("output", ["torque", "attitude"])
def test_batches_broadcast_over_any_leading_axes_as_each_run_alone(output):
    # GIVEN one measured state for a (2, 3) grid of references, each with its own yaw
    references = np.arange(18.0).reshape(2, 3, 3) / 10.0
    yaws = np.linspace(-3.0, 3.0, 6).reshape(2, 3)
    grid = FlightController(law="sosmc", output=output)
    singles = [[FlightController(law="sosmc", output=output) for _ in range(3)] for _ in range(2)]
    for k in range(4):
        cmd = grid.update(k / 250, hovering(), Reference(position=references, yaw=yaws, yaw_rate=0.1))
        assert cmd.u.shape == (2, 3, 6) and cmd.thrust.shape == (2, 3)
        for i, j in np.ndindex(2, 3):
            one = singles[i][j].update(k / 250, hovering(),
                                       Reference(position=references[i, j], yaw=yaws[i, j], yaw_rate=0.1))
            assert cmd.u[i, j] == pytest.approx(one.u)
            assert cmd.attitude_reference[i, j] == pytest.approx(one.attitude_reference)
            assert cmd.diagnostics.torque_clipped[i, j].tolist() == one.diagnostics.torque_clipped.tolist()
            if output == "torque":
                assert cmd.torque[i, j] == pytest.approx(one.torque)
            else:
                assert cmd.attitude[i, j] == pytest.approx(one.attitude)
                assert cmd.body_rates[i, j] == pytest.approx(one.body_rates)


def test_warm_up_compiles_what_a_flight_of_that_law_runs():
    from fcservice.control import bc, cascade_kernels

    warm_up(laws=("bc",), outputs=("torque",))
    for kernel in (cascade_kernels.measured_kernel, cascade_kernels.attitude_command_kernel,
                   cascade_kernels.torque_kernel, bc._step_kernel):
        assert kernel.signatures, kernel


def test_large_errors_clip_thrust_and_tilt_and_say_so():
    fc = FlightController(law="bc", output="attitude")
    cmd = fc.update(0.0, hovering(), Reference(position=(50.0, 0.0, 40.0)))
    assert cmd.diagnostics.thrust_clipped and cmd.thrust == pytest.approx(VEHICLE.thrust_max)
    assert cmd.diagnostics.tilt_clipped
    fc = FlightController(law="bc", output="torque")
    for k in range(50):
        cmd = fc.update(k / 250, hovering(), Reference(position=(50.0, 0.0, 2.0)))
    assert np.all(np.abs(cmd.torque) <= VEHICLE.torque_max + 1e-12)
    assert np.all(np.abs(cmd.attitude_reference[:2]) <= VEHICLE.tilt_max + 1e-9)


def test_a_limited_law_commands_only_torques_the_rotors_give_and_says_so():
    """SOSMC's u_max is a body-torque limit: tilted 1 rad in roll and pitch with a large attitude
    error the law wants more than the rotors give; the cascade limits the body torque (roll and
    pitch to their box, yaw to what the rotors have left), so the plant's own mixer clips no
    rotor, and the law's U is bound where it applies (Euler coordinates: U_ψ is not τ_z)."""
    from plant.mixer import forces_to_rotor_speeds
    from plant.params import VehicleParams

    fc = FlightController(law="sosmc", output="torque")
    tilted = hovering(euler=(1.0, 1.0, -1.0))
    for k in range(25):
        cmd = fc.update(k / 250, tilted, Reference(attitude=(0.0, 0.0, 1.0)))
        u4 = np.r_[cmd.thrust, cmd.torque[0] / VEHICLE.arm, cmd.torque[1] / VEHICLE.arm, cmd.torque[2]]
        _, saturated = forces_to_rotor_speeds(u4, VehicleParams(), omega_min=VEHICLE.rotor_speed_min * (1 - 1e-9))
        assert not saturated
    limit = fc.config.torque_limit
    np.testing.assert_allclose(limit, sosmc.Gains.tuned().u_max[3:] * [VEHICLE.arm, VEHICLE.arm, 1.0])
    assert np.all(cmd.diagnostics.torque_clipped)
    assert cmd.torque[0] == pytest.approx(-limit[0])  # roll back towards level, at its box
    assert 0.0 < cmd.torque[2] < limit[2]  # yaw gets the rotors' remaining margin, less than its box
    assert abs(cmd.u[5]) > cmd.torque[2]


def test_reset_starts_again_as_a_fresh_controller():
    fc, fresh = FlightController(law="fobc"), FlightController(law="fobc")
    for k in range(20):
        fc.update(k / 250, hovering(position=(0.3, 0.0, 2.0)), Reference(position=(1.0, 0.0, 2.0)))
    fc.reset()
    a = fc.update(0.0, hovering(), Reference(position=(1.0, 0.0, 2.0)))
    b = fresh.update(0.0, hovering(), Reference(position=(1.0, 0.0, 2.0)))
    assert a.thrust == b.thrust and np.array_equal(a.attitude, b.attitude)


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: VehicleState([0, 0], [0, 0, 0], [1, 0, 0, 0], [0, 0, 0]), r"position must have shape \(\.\.\., 3\)"),
        (lambda: VehicleState([0, 0, np.nan], [0, 0, 0], [1, 0, 0, 0], [0, 0, 0]), "position must be finite"),
        (lambda: VehicleState([0, 0, 0], [0, 0, 0], [1, 0, 0, 0.1], [0, 0, 0]), "unit quaternion"),
        (lambda: VehicleState([0, 0, 0], [0, 0, 0], [1, 0, 0, 0], "fast"), "body_rates must be numeric"),
        (lambda: Reference(), "either a position"),
        (lambda: Reference(position=(0, 0, 1), attitude=(0, 0, 0)), "not both"),
        (lambda: Reference(position=(0, 0, 1), yaw=np.inf), "yaw must be finite"),
        (lambda: Reference(attitude=(0, 0, 0), velocity=(0, 0, 0)), "need a position"),
        (lambda: VehicleState(np.zeros((2, 3)), np.zeros((3, 3)), [1, 0, 0, 0], np.zeros(3)), "batch shapes"),
    ],
)
def test_bad_inputs_are_value_errors_that_say_what_is_wrong(make, match):
    with pytest.raises(ControlInputError, match=match):
        make()
    assert issubclass(ControlInputError, ValueError)


def test_bad_options_are_value_errors():
    with pytest.raises(UnknownLawError, match="choose one of"):
        FlightController(law="lqr")
    with pytest.raises(UnknownLawError, match="preset"):
        FlightController(law="bc", preset="best")
    with pytest.raises(ValueError, match="output"):
        FlightController(output="rates")
    with pytest.raises(ValueError, match="rate_hz"):
        FlightController(rate_hz=0)
    with pytest.raises(UnknownLawError, match="gains must be"):
        FlightController(law="fobc", gains=bc.Gains.tuned())


def test_time_must_not_go_backwards_or_be_nan():
    fc = FlightController(law="bc")
    fc.update(1.0, hovering(), Reference(position=(0.0, 0.0, 2.0)))
    with pytest.raises(ControlInputError, match="must increase.*backwards"):
        fc.update(0.5, hovering(), Reference(position=(0.0, 0.0, 2.0)))
    with pytest.raises(ControlInputError, match="must increase.*same time twice"):
        fc.update(1.0, hovering(), Reference(position=(0.0, 0.0, 2.0)))
    with pytest.raises(ControlInputError, match="finite"):
        fc.update(np.nan, hovering(), Reference(position=(0.0, 0.0, 2.0)))


def test_custom_gains_and_readable_reprs():
    fc = FlightController(law="bc", gains=bc.Gains(c=2.0, c_check=3.0), output="torque")
    assert fc.preset == "custom" and fc.gains.c.tolist() == [2.0] * 6
    assert repr(fc) == "FlightController(law='bc', preset='custom', output='torque', rate_hz=250)"
    state = hovering()
    assert repr(state).startswith("VehicleState(position=[0., 0., 2.]")
    cmd = fc.update(0.0, state, Reference(position=(0.0, 0.0, 2.0)))
    assert "thrust=" in repr(cmd) and "Diagnostics(law='bc'" in repr(cmd)


finite = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False, allow_infinity=False)
vector3 = st.tuples(finite, finite, finite)
quaternion = st.tuples(*(st.floats(-1.0, 1.0),) * 4).filter(lambda q: np.linalg.norm(q) > 0.1)
rates = st.tuples(*(st.floats(-50.0, 50.0),) * 3)


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("output", ["torque", "attitude"])
@settings(max_examples=15, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(position=vector3, velocity=vector3, q=quaternion, w=rates, target=vector3, yaw=st.floats(-10.0, 10.0),
       attitude_only=st.booleans())
def test_no_nan_or_inf_out_for_any_finite_input(law, output, position, velocity, q, w, target, yaw, attitude_only):
    fc = FlightController(law=law, output=output)
    state = VehicleState(position, velocity, np.array(q) / np.linalg.norm(q), w)
    reference = Reference(attitude=np.clip(target, -1.0, 1.0)) if attitude_only else Reference(position=target, yaw=yaw)
    for k in range(3):
        cmd = fc.update(k / 250, state, reference)
        values = [cmd.thrust, cmd.u, cmd.attitude_reference, cmd.diagnostics.adaptive_norm]
        values += [v for v in (cmd.torque, cmd.attitude, cmd.body_rates) if v is not None]
        assert all(np.all(np.isfinite(v)) for v in values), cmd
        assert VEHICLE.thrust_min <= cmd.thrust <= VEHICLE.thrust_max
