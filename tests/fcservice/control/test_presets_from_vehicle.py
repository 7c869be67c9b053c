"""Presets derived from the vehicle (issue 16): unchanged on the thesis vehicle, the same closed
loop on another one (``docs/tuning.md``, presets from the vehicle)."""

from __future__ import annotations

import json
import warnings
from dataclasses import fields, is_dataclass
from pathlib import Path

import numpy as np
import pytest

from fcservice.control import afnn_dbc, nnfobc, pid, sosmc
from fcservice.control.cascade import FlightController, ThesisVehicleAssumed
from fcservice.control.laws import LAWS, PRESETS, preset_gains
from fcservice.control.subsystems import SubsystemInputs, authority_ratio, hover_input_gains
from fcservice.control.types import Reference, VehicleState
from fcservice.control.vehicle import NominalVehicle

#: Every preset's gains on the thesis vehicle as they were before the presets took a vehicle
#: (commit 8af45db, written by the same flattening as `_leaves`).
SNAPSHOT = Path(__file__).parent / "reference" / "presets_thesis_vehicle.json"

#: A 30 g quad with rotorpy's Crazyflie numbers: 100 times the thesis vehicle's roll authority.
CRAZYFLIE = NominalVehicle(
    mass=0.03,
    ixx=1.43e-5,
    iyy=1.43e-5,
    izz=2.89e-5,
    rotor_inertia=0.0,
    arm=0.043,
    k_f=2.3e-8,
    k_m=7.8e-10,
    rotor_speed_max=2500.0,
    rotor_speed_min=250.0,
)
DT = 0.004


def _leaves(obj: object, prefix: str) -> dict[str, list[float | str]]:
    out: dict[str, list[float | str]] = {}
    for f in fields(obj):  # type: ignore[arg-type]
        value = getattr(obj, f.name)
        key = f"{prefix}.{f.name}"
        if is_dataclass(value):
            out.update(_leaves(value, key))
        elif isinstance(value, (np.ndarray, float, int, bool)):
            array = np.asarray(value, dtype=float).ravel().tolist()
            out[key] = [x if np.isfinite(x) else str(x) for x in array]
    return out


def test_every_preset_on_the_thesis_vehicle_is_what_it_was_before_it_took_a_vehicle():
    snapshot = json.loads(SNAPSHOT.read_text())
    now: dict[str, list[float | str]] = {}
    for law in LAWS:
        for preset in PRESETS:
            now.update(_leaves(preset_gains(law, preset, NominalVehicle()), f"{law}.{preset}"))
    # the one new field: NNFOBC's bound on Ĝ's weights, the old common bound on this vehicle
    for key in [k for k in now if k.endswith(".g_weight_bound")]:
        assert now.pop(key) == snapshot[key.replace("g_weight_bound", "weight_bound")]
    # and PX4PID's drag feed-forward c/m: none on the thesis vehicle (no drag)
    for key in [k for k in now if k.endswith(".drag_per_mass")]:
        assert now.pop(key) == [0.0]
    assert now == snapshot


def test_the_authority_ratio_is_one_on_the_thesis_vehicle_and_g_over_g_elsewhere():
    assert authority_ratio(NominalVehicle()).tolist() == [1.0] * 6
    np.testing.assert_allclose(
        authority_ratio(CRAZYFLIE) * hover_input_gains(NominalVehicle()), hover_input_gains(CRAZYFLIE)
    )
    assert authority_ratio(CRAZYFLIE)[3] > 50.0  # the case of issue 16: G_roll 100 times larger


@pytest.mark.parametrize("preset", PRESETS)
def test_afnn_dbc_keeps_lambda2_g_and_its_discrete_stability_margin_on_any_vehicle(preset):
    thesis_vehicle, small = (getattr(afnn_dbc.Gains, preset)(v) for v in (NominalVehicle(), CRAZYFLIE))
    np.testing.assert_allclose(
        small.lambda2 * hover_input_gains(CRAZYFLIE), thesis_vehicle.lambda2 * hover_input_gains(NominalVehicle())
    )
    assert np.all(small.lambda2 * hover_input_gains(CRAZYFLIE) * DT < 0.5)  # the limit is 2
    if small.pi_max is not None:  # the guard keeps the same share of the stability limit

        def share(gains: afnn_dbc.Gains, vehicle: NominalVehicle) -> np.ndarray:
            return gains.pi_max / afnn_dbc.stable_pi_max(gains, hover_input_gains(vehicle), 1.0, DT)

        np.testing.assert_allclose(share(small, CRAZYFLIE), share(thesis_vehicle, NominalVehicle()))


@pytest.mark.parametrize("law", ["nnbc", "nnfobc"])
@pytest.mark.parametrize("preset", PRESETS)
def test_nn_laws_start_inside_their_weight_bounds_on_a_small_vehicle(law, preset):
    gains = preset_gains(law, preset, CRAZYFLIE)
    g = hover_input_gains(CRAZYFLIE)
    # equal weights with Ĝ(χ0) = G: their norm must be inside the bound, or the projection
    # shrinks Ĝ at the first step (issue 16: 1.49 m g of thrust at a perfect hover)
    inputs = nnfobc.basis(gains, _hover_inputs(g))
    start = np.linalg.norm(g[:, None] / inputs.sum(axis=-1)[..., None] * np.ones(inputs.shape[-1]), axis=-1)
    assert np.all(start < gains.g_weight_bound)
    thesis_vehicle = preset_gains(law, preset)
    np.testing.assert_allclose(gains.alpha / g**2, thesis_vehicle.alpha / hover_input_gains(NominalVehicle()) ** 2)


def _hover_inputs(g: np.ndarray) -> SubsystemInputs:
    zeros = np.zeros(6)
    return SubsystemInputs(zeros, zeros, zeros, zeros, zeros, np.array([0.0, 0.0, -9.81, 0.0, 0.0, 0.0]), g)


@pytest.mark.parametrize("law", LAWS)
def test_every_tuned_law_holds_a_perfect_hover_of_a_30_g_quad_at_its_weight(law):
    controller = FlightController(law=law, output="torque", vehicle=CRAZYFLIE)
    state = VehicleState(
        position=np.zeros(3), velocity=np.zeros(3), quaternion=np.array([1.0, 0.0, 0.0, 0.0]), body_rates=np.zeros(3)
    )
    reference = Reference(position=np.zeros(3))
    thrust = [float(controller.update(k * DT, state, reference).thrust) for k in range(25)]
    np.testing.assert_allclose(thrust, CRAZYFLIE.hover_thrust, rtol=0.01)


def test_pid_tuned_keeps_its_bandwidths_and_takes_the_vehicle_s_limits():
    thesis_vehicle, small = pid.Gains.tuned(NominalVehicle()), pid.Gains.tuned(CRAZYFLIE)
    np.testing.assert_array_equal(small.k_p, thesis_vehicle.k_p)
    np.testing.assert_allclose(small.output_limit[3:], pid.px4_rate_scale(CRAZYFLIE))
    # the thesis preset is PX4's defaults as PX4 scales them: normalised torque on this vehicle
    np.testing.assert_allclose(
        pid.Gains.thesis(CRAZYFLIE).k_p[3:] / pid.px4_rate_scale(CRAZYFLIE),
        pid.Gains.thesis().k_p[3:] / pid.px4_rate_scale(NominalVehicle()),
    )


def test_sliding_mode_limits_are_the_vehicle_s_hover_allocation():
    np.testing.assert_allclose(sosmc.Gains.tuned(CRAZYFLIE).u_max, sosmc.hover_allocation_limits(CRAZYFLIE))
    np.testing.assert_allclose(
        preset_gains("afcn_csosmc", "tuned", CRAZYFLIE).u_max, sosmc.hover_allocation_limits(CRAZYFLIE)
    )


def test_a_controller_without_a_vehicle_says_it_assumes_the_thesis_vehicle():
    with pytest.warns(ThesisVehicleAssumed, match="thesis vehicle"):
        FlightController(law="bc")
    with warnings.catch_warnings():
        warnings.simplefilter("error", ThesisVehicleAssumed)
        controller = FlightController(law="bc", vehicle=CRAZYFLIE)
    assert controller.config.vehicle == CRAZYFLIE


def test_the_service_loads_a_preset_for_the_vehicle_it_flies():
    from fcservice.service.params import ParamStore

    store = ParamStore.defaults().with_value("FC_TILT_MAX", 20.0).with_value("FC_PRESET", PRESETS.index("tuned"))
    # PID's horizontal acceleration limit is g tan(tilt_max) of the service's vehicle
    assert store["PID_OUTLIM_XY"] == pytest.approx(9.81 * np.tan(np.radians(20.0)), rel=1e-6)
    assert ParamStore.defaults()["PID_OUTLIM_XY"] == pytest.approx(9.81 * np.tan(np.radians(35.0)), rel=1e-6)
