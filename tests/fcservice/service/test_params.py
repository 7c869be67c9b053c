"""The parameter declaration and its store: ranges, types, presets, atomic persistence."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from fcservice.control.laws import LAWS, law_module
from fcservice.service.params import (
    BY_NAME,
    PARAMETERS,
    ParamFileError,
    ParamRejected,
    ParamStore,
    load_params,
    save_params,
)


def test_every_name_is_mavlink_sized_upper_case_and_unique():
    names = [p.name for p in PARAMETERS]
    assert len(names) == len(set(names))
    assert all(len(n) <= 16 and n == n.upper() for n in names)
    for required in ("FC_CTRL", "FC_OUTPUT", "FC_PRESET", "FC_SCENARIO", "FC_RATE_HZ", "FC_TILT_MAX",
                     "FC_THR_MIN", "FC_THR_MAX"):
        assert required in BY_NAME
    assert BY_NAME["FC_CTRL"].enum == tuple(n.upper() for n in LAWS)


@pytest.mark.parametrize("law", LAWS)
def test_gain_parameters_cover_every_numeric_gains_field_of_every_law(law):
    # over LAWS, not over the laws that have parameters: a law left out of the table fails here
    gains = law_module(law).Gains.tuned()
    fields = {p.field for p in PARAMETERS if p.law == law}
    numeric = {f.name for f in dataclasses.fields(gains)
               if isinstance(getattr(gains, f.name), np.ndarray)
               and getattr(gains, f.name).dtype.kind == "f" and getattr(gains, f.name).shape == (6,)}
    assert numeric and numeric <= fields


def test_refused_writes_leave_the_store_unchanged():
    store = ParamStore.defaults()
    for name, value, match in [("FC_CTRL", len(LAWS), "out of range"), ("FC_CTRL", 2.5, "integer"),
                               ("FC_TILT_MAX", float("nan"), "finite"), ("NO_SUCH", 1, "no parameter")]:
        with pytest.raises(ParamRejected, match=match):
            store.with_value(name, value)
    assert store == ParamStore.defaults()


def test_preset_write_loads_that_presets_gains_and_gains_apply_to_the_law():
    store = ParamStore.defaults().with_value("FC_PRESET", 0)
    thesis = law_module("bc").Gains.thesis()
    assert store["BC_C_XY"] == pytest.approx(float(thesis.c[0]))
    store = store.with_value("BC_C_XY", 0.7)
    gains = store.gains("bc", law_module("bc").Gains.tuned())
    np.testing.assert_allclose(gains.c[:2], 0.7)
    np.testing.assert_allclose(gains.c[2:], thesis.c[2:])


def test_save_then_load_round_trips_and_bad_files_are_user_errors(tmp_path):
    path = tmp_path / "sub" / "params.json"
    store = ParamStore.defaults().with_values({"FC_CTRL": 0, "FC_TILT_MAX": 20.0})
    save_params(store, path)
    assert load_params(path) == store
    assert list(path.parent.iterdir()) == [path]  # no temporary file left behind
    path.write_text(json.dumps({"FC_CTRL": 99}))
    with pytest.raises(ParamFileError, match="FC_CTRL=99 out of range"):
        load_params(path)
    path.write_text("{not json")
    with pytest.raises(ParamFileError, match="cannot read"):
        load_params(path)
    assert load_params(tmp_path / "absent.json") == ParamStore.defaults()


def test_a_bound_switched_off_is_exposed_as_zero_and_comes_back_infinite(tmp_path):
    import math

    from fcservice.control import afcn_csosmc
    from fcservice.service.params import BY_NAME, PARAMETERS, ParamStore, load_params, save_params

    # every value a ground station sees is a finite number
    assert all(math.isfinite(v) for p in PARAMETERS for v in (p.default, p.min, p.max))
    limit = BY_NAME["CSMC_U_MAX_XY"]  # tuned AFCN-CSOSMC leaves x, y unbounded
    assert limit.bound and limit.default == 0.0 and "0: no bound" in limit.description
    store = ParamStore.defaults()
    tuned = afcn_csosmc.Gains.tuned()
    gains = store.gains("afcn_csosmc", tuned)
    assert math.isinf(gains.u_max[0]) and gains.u_max[3] == tuned.u_max[3]
    save_params(store.with_value("CSMC_U_MAX_XY", 2.5), tmp_path / "p.json")
    loaded = load_params(tmp_path / "p.json")
    assert loaded.gains("afcn_csosmc", tuned).u_max[0] == 2.5
