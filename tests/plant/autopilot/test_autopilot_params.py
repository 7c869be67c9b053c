"""plant.autopilot.params: the plant's parameters as data, ranges, and both INT32 encodings."""

from __future__ import annotations

import struct

import pytest

from plant.autopilot.params import (
    PARAMETERS,
    ParamError,
    attitude_gains,
    decode_param_value,
    default_values,
    encode_param_value,
    set_value,
    spec_by_name,
    vehicle_params,
)
from plant.params import VehicleParams


def bytewise(value: int) -> float:
    return struct.unpack("<f", struct.pack("<i", value))[0]


def test_every_parameter_is_declared_properly() -> None:
    names = [spec.name for spec in PARAMETERS]
    assert len(names) == len(set(names))
    for spec in PARAMETERS:
        assert len(spec.name) <= 16 and spec.name == spec.name.upper()
        assert spec.minimum <= spec.default <= spec.maximum, spec.name
        assert spec.description
    assert {"SIM_SCENARIO", "SIM_DIST_EN", "SIM_MODEL", "SIM_RIG", "COM_OF_LOSS_T", "COM_OBL_RC_ACT"} <= set(names)
    assert spec_by_name("COM_OF_LOSS_T").default == 1.0


@pytest.mark.parametrize("value", [0, 1, 5, -1])
def test_int32_is_sent_bytewise_and_accepted_both_ways(value: int) -> None:
    spec = spec_by_name("SIM_SCENARIO")
    carried = encode_param_value(spec, value)
    assert struct.unpack("<i", struct.pack("<f", carried))[0] == value
    assert decode_param_value(spec, carried) == value
    assert decode_param_value(spec, float(value)) == value  # C cast


def test_set_value_checks_ranges_and_choices() -> None:
    values = default_values()
    assert set_value(values, "COM_OF_LOSS_T", 0.5)["COM_OF_LOSS_T"] == 0.5
    assert values["COM_OF_LOSS_T"] == 1.0  # not mutated
    with pytest.raises(ParamError, match="outside"):
        set_value(values, "COM_OF_LOSS_T", 0.0)
    with pytest.raises(ParamError, match="not one of"):
        set_value(values, "COM_OBL_RC_ACT", bytewise(2))
    assert set_value(values, "COM_OBL_RC_ACT", bytewise(4))["COM_OBL_RC_ACT"] == 4
    with pytest.raises(ParamError, match="integer"):
        set_value(values, "SIM_MODEL", 0.5)
    with pytest.raises(ParamError, match="unknown"):
        set_value(values, "NO_SUCH", 1.0)


def test_values_become_a_vehicle_and_gains() -> None:
    values = default_values()
    assert vehicle_params(values) == VehicleParams()
    heavier = vehicle_params(set_value(values, "VEH_MASS", 0.8))
    assert heavier.mass == pytest.approx(0.8)
    gains = attitude_gains(set_value(values, "MC_ROLL_P", 4.0))
    assert gains.attitude_p[0] == 4.0
