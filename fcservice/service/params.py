"""The service's parameters, declared once as data, and the store that holds their values.

`PARAMETERS` is the single declaration (name, type, unit, range, default, description, enum
labels) that the MAVLink parameter server, the command line and the docs read. The gains of
every law are not retyped here: they are derived from the fields of each law's frozen
``Gains`` dataclass (`fcservice.control.<law>.Gains`), one parameter per field and subsystem
group (``XY`` = x, y; ``Z``; ``ATT`` = φ, θ; ``YAW``), with the ``tuned`` preset as default.

`ParamStore` is immutable: `ParamStore.with_value` validates one write and returns a new store
or raises `ParamRejected` (a ValueError saying why, with the MAVLink PARAM_ERROR code).
`save_params` writes atomically (temporary file + rename), so a crash never leaves half a file.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import json
import math
import os
import tempfile
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any, Literal, Protocol

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from fcservice.control.divergence import GuardLimits
from fcservice.control.laws import LAWS, PRESETS
from fcservice.control.vehicle import NominalVehicle
from fcservice.setpoint import OUTPUTS, THRUST_LIMITS

ParamType = Literal["INT32", "REAL32"]
Value = int | float

MAV_PARAM_TYPE: dict[str, int] = {
    "INT32": mavlink.MAV_PARAM_TYPE_INT32,
    "REAL32": mavlink.MAV_PARAM_TYPE_REAL32,
}
MAX_NAME_LENGTH = 16  # PARAM_VALUE.param_id is char[16]

#: Subsystem groups of the gain parameters: name suffix -> indices in AXES order.
GAIN_GROUPS: dict[str, tuple[int, ...]] = {"XY": (0, 1), "Z": (2,), "ATT": (3, 4), "YAW": (5,)}

#: Parameter-name prefix of each law's gains (names must fit in 16 characters).
GAIN_PREFIX: dict[str, str] = {
    "pid": "PID",
    "bc": "BC",
    "fobc": "FOBC",
    "nnbc": "NNBC",
    "nnfobc": "NN",
    "afnn_dbc": "AF",
    "sosmc": "SMC",
    "afcn_csosmc": "CSMC",
    "px4pid": "PX4",
}

#: Short forms that keep gain names within 16 characters (PX4 style).
_WORD_ABBREVIATIONS: dict[str, str] = {
    "gamma": "GAM",
    "sigma": "SIG",
    "epsilon": "EPS",
    "lambda": "LAM",
    "alpha": "ALP",
    "delta": "DEL",
    "beta": "BET",
    "rho": "RHO",
    "eta": "ETA",
    "tau": "TAU",
    "varrho": "VRHO",
    "c_check": "CC",
    "boundary_layer": "BLAYER",
    "ccheck": "CC",
    "smooth": "SMO",
    "bound": "BND",
    "scale": "SCL",
    "weight": "W",
    "width": "WID",
    "limit": "LIM",
    "integral": "INT",
    "gain": "K",
    "velocity": "VEL",
    "position": "POS",
    "attitude": "ATT",
    "rate": "RT",
    "initial": "INI",
    "minimum": "MIN",
    "maximum": "MAX",
    "order": "ORD",
    "filter": "FLT",
    "projection": "PRJ",
}


class ParamRejected(ValueError):
    """A parameter write that was refused; `error` is the MAVLink MAV_PARAM_ERROR code."""

    def __init__(self, message: str, error: int) -> None:
        super().__init__(message)
        self.error = error


class ParamFileError(ValueError):
    """A parameter file that cannot be read or holds values that are not accepted."""


@dataclass(frozen=True)
class Parameter:
    """One parameter: what it is, its unit, its range and its default."""

    name: str
    type: ParamType
    default: Value
    min: Value
    max: Value
    unit: str
    description: str
    enum: tuple[str, ...] = ()
    law: str | None = None  # the law whose gain this is
    field: str | None = None  # the Gains field
    axes: tuple[int, ...] = ()  # AXES indices the value applies to (empty: a scalar field)
    bound: bool = False  # a limit the law may go without: 0 stands for "none" (an infinite gain)

    def __post_init__(self) -> None:
        if len(self.name) > MAX_NAME_LENGTH or self.name != self.name.upper():
            raise ValueError(f"parameter name {self.name!r} must be upper case, ≤ 16 characters")
        if not self.min <= self.default <= self.max:
            raise ValueError(f"{self.name}: default {self.default} outside [{self.min}, {self.max}]")

    @property
    def mav_type(self) -> int:
        return MAV_PARAM_TYPE[self.type]

    def check(self, value: Value) -> Value:
        """The value as stored (int for INT32), or ParamRejected saying why not."""
        if self.type == "INT32":
            if isinstance(value, float) and not value.is_integer():
                raise ParamRejected(
                    f"{self.name} is an integer, got {value}", mavlink.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE
                )
            value = int(value)
        else:
            value = float(value)
            if not math.isfinite(value):
                raise ParamRejected(
                    f"{self.name} must be finite, got {value}", mavlink.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE
                )
        if not self.min <= value <= self.max:
            raise ParamRejected(
                f"{self.name}={_show(value)} out of range [{_show(self.min)}, {_show(self.max)}]"
                + (f" {self.unit}" if self.unit else ""),
                mavlink.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE,
            )
        return value


def _show(value: Value) -> str:
    return str(value) if isinstance(value, int) else f"{value:g}"


def _core_parameters(scenario_count: int) -> tuple[Parameter, ...]:
    return (
        Parameter(
            "FC_CTRL",
            "INT32",
            LAWS.index("nnfobc"),
            0,
            len(LAWS) - 1,
            "",
            "Active control law; switches live, bumplessly, at the next step",
            enum=tuple(name.upper() for name in LAWS),
        ),
        Parameter(
            "FC_OUTPUT",
            "INT32",
            0,
            0,
            1,
            "",
            "Setpoint sent to the vehicle: SET_ATTITUDE_TARGET or SET_ACTUATOR_CONTROL_TARGET",
            enum=tuple(name.upper() for name in OUTPUTS),
        ),
        Parameter(
            "FC_PRESET",
            "INT32",
            PRESETS.index("tuned"),
            0,
            len(PRESETS) - 1,
            "",
            "Gain preset; writing it loads that preset into every gain parameter",
            enum=tuple(name.upper() for name in PRESETS),
        ),
        Parameter(
            "FC_SCENARIO",
            "INT32",
            -1,
            -1,
            scenario_count - 1,
            "",
            "Scenario flown (index in the catalogue; -1: hold); not changed in flight",
        ),
        Parameter("FC_RATE_HZ", "INT32", 250, 20, 1000, "Hz", "Control loop rate; not changed in flight"),
        Parameter(
            "FC_TILT_MAX",
            "REAL32",
            35.0,
            5.0,
            80.0,
            "deg",
            "Largest tilt the cascade asks for (clip of the II.29 arcsin arguments); not in flight",
        ),
        Parameter(
            "FC_THR_MIN",
            "REAL32",
            THRUST_LIMITS[0],
            0.0,
            0.5,
            "norm",
            "Smallest collective thrust, as a fraction of the vehicle's maximum",
        ),
        Parameter(
            "FC_THR_MAX",
            "REAL32",
            THRUST_LIMITS[1],
            0.5,
            1.0,
            "norm",
            "Largest collective thrust, as a fraction of the vehicle's maximum",
        ),
        Parameter(
            "FC_HOLD_ALT", "REAL32", 2.0, 0.5, 50.0, "m", "Altitude the service takes off to when holding (no scenario)"
        ),
        Parameter("FC_TEL_HZ", "REAL32", 10.0, 0.5, 100.0, "Hz", "Largest rate of each MQTT telemetry stream"),
    )


def _guard_parameters() -> tuple[Parameter, ...]:
    """The divergence detector (`fcservice.control.divergence`); defaults from `GuardLimits`."""
    limits = GuardLimits()
    return (
        Parameter(
            "FC_GUARD_EN",
            "INT32",
            1,
            0,
            1,
            "",
            "Divergence detector: a diverging law hands the vehicle to PID (FC_CTRL becomes PID)",
            enum=("OFF", "ON"),
        ),
        Parameter(
            "FC_GUARD_UFAC",
            "REAL32",
            limits.command_factor,
            1.5,
            1000.0,
            "",
            "Runaway command: |U| beyond this many times the vehicle's authority for FC_GUARD_WIN",
        ),
        Parameter(
            "FC_GUARD_TILT",
            "REAL32",
            round(math.degrees(limits.tilt), 6),
            10.0,
            180.0,
            "deg",
            "Runaway attitude: tilt beyond this for FC_GUARD_WIN",
        ),
        Parameter(
            "FC_GUARD_RATE",
            "REAL32",
            limits.body_rate,
            1.0,
            100.0,
            "rad/s",
            "Runaway rates: a body rate beyond this for FC_GUARD_WIN",
        ),
        Parameter(
            "FC_GUARD_WIN", "REAL32", limits.window, 0.0, 5.0, "s", "How long a runaway command, tilt or rate must last"
        ),
        Parameter(
            "FC_GUARD_POS",
            "REAL32",
            limits.position_error,
            0.1,
            1000.0,
            "m",
            "Runaway position: error beyond this for FC_GUARD_POSWIN",
        ),
        Parameter(
            "FC_GUARD_POSWIN",
            "REAL32",
            limits.position_window,
            0.0,
            30.0,
            "s",
            "How long a runaway position error must last",
        ),
    )


def guard_limits(store: ParamStore) -> GuardLimits | None:
    """The detector's limits from the FC_GUARD_* values; None when FC_GUARD_EN is 0."""
    if not int(store["FC_GUARD_EN"]):
        return None
    return GuardLimits(
        command_factor=float(store["FC_GUARD_UFAC"]),
        tilt=math.radians(float(store["FC_GUARD_TILT"])),
        body_rate=float(store["FC_GUARD_RATE"]),
        window=float(store["FC_GUARD_WIN"]),
        position_error=float(store["FC_GUARD_POS"]),
        position_window=float(store["FC_GUARD_POSWIN"]),
    )


def _field_code(path: tuple[str, ...], room: int) -> str:
    """A gain field's part of the parameter name, at most `room` characters."""
    words = path[-1].split("_")
    code = _WORD_ABBREVIATIONS.get(path[-1]) or "_".join(_WORD_ABBREVIATIONS.get(w, w.upper()) for w in words)
    if len(code) > room:
        code = code.replace("_", "")
    if len(code) > room:
        code = "".join(_WORD_ABBREVIATIONS.get(w, w.upper())[:3] for w in words)
    return code[:room]


def _gain_value(value: Any) -> np.ndarray | None:
    """A Gains field as floats over AXES (or a scalar), None when it is not a tunable real."""
    if not isinstance(value, (float, np.floating, np.ndarray)):
        return None
    array = np.asarray(value)
    if array.dtype.kind != "f" or array.ndim > 1 or array.ndim == 1 and array.shape != (6,):
        return None
    return array


def _gain_leaves(gains: Any, path: tuple[str, ...] = ()) -> Iterator[tuple[tuple[str, ...], np.ndarray]]:
    """(field path, value) of every tunable real of a Gains, nested Gains included."""
    for f in dataclasses.fields(gains):
        value = getattr(gains, f.name)
        if dataclasses.is_dataclass(value) and type(value).__name__ == "Gains":
            yield from _gain_leaves(value, (*path, f.name))
            continue
        array = _gain_value(value)
        if array is not None:
            yield (*path, f.name), array


def _leaf(gains: Any, path: tuple[str, ...]) -> Any:
    for name in path:
        gains = getattr(gains, name)
    return gains


def _replace_leaf(gains: Any, path: tuple[str, ...], value: Any) -> Any:
    if len(path) == 1:
        return dataclasses.replace(gains, **{path[0]: value})
    inner = getattr(gains, path[0])
    return dataclasses.replace(gains, **{path[0]: _replace_leaf(inner, path[1:], value)})


def _gain_range(default: float) -> tuple[float, float]:
    # A gain's sign is part of the law's design: the range keeps it and allows 100x either way.
    span = max(100.0 * abs(default), 10.0)
    return (0.0, span) if default >= 0 else (-span, 0.0)


def _group_value(value: np.ndarray, axes: tuple[int, ...]) -> float:
    return float(value[axes[0]]) if axes else float(value)


# A parameter is a finite number, but a law's bound may be switched off (an infinite gain):
# such a bound is exposed with 0 meaning "none", a limit of 0 being no use to any law.
_NO_BOUND_SPAN = 1e6


def _to_param(param: Parameter, gain: float) -> float:
    return 0.0 if param.bound and math.isinf(gain) else gain


def _from_param(param: Parameter, value: float) -> float:
    return math.inf if param.bound and value == 0.0 else value


def gain_parameters(law: str, gains_cls: GainsClass) -> tuple[Parameter, ...]:
    """One parameter per tunable field of ``gains_cls`` and subsystem group (default: tuned)."""
    tuned = gains_cls.tuned()
    thesis = gains_cls.thesis()
    result = []
    for path, value in _gain_leaves(tuned):
        groups = GAIN_GROUPS.items() if value.ndim == 1 else [("", ())]
        thesis_value = _gain_value(_leaf(thesis, path))
        values = [value] if thesis_value is None else [value, thesis_value]
        bound = any(np.any(np.isinf(v)) for v in values)
        for suffix, axes in groups:
            # the same field code for every group: room for the longest suffix ("_ATT")
            room = MAX_NAME_LENGTH - len(GAIN_PREFIX[law]) - 1 - (4 if suffix else 0)
            name = "_".join(part for part in (GAIN_PREFIX[law], _field_code(path, room), suffix) if part)
            finite = [g for g in (_group_value(v, axes) for v in values) if math.isfinite(g)]
            ranges = [_gain_range(g) for g in finite] or [(0.0, _NO_BOUND_SPAN)]
            lo, hi = min(r[0] for r in ranges), max(r[1] for r in ranges)
            default = _group_value(value, axes)
            group_text = {"XY": "x, y", "Z": "z", "ATT": "roll, pitch", "YAW": "yaw"}.get(suffix, "all")
            result.append(
                Parameter(
                    name,
                    "REAL32",
                    0.0 if math.isinf(default) else default,
                    lo,
                    hi,
                    "",
                    f"{law.upper()} gain {'.'.join(path)} ({group_text} subsystems)"
                    + (" (0: no bound)" if bound else ""),
                    law=law,
                    field=".".join(path),
                    axes=axes,
                    bound=bound,
                )
            )
    return tuple(result)


class GainsClass(Protocol):
    """A law's `Gains` class, as far as its parameters need it: its two presets."""

    def tuned(self) -> Any: ...

    def thesis(self) -> Any: ...


def _law_gains_classes() -> Iterator[tuple[str, GainsClass]]:
    for law in LAWS:
        module_name = f"fcservice.control.{law}"
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            continue  # a law not built yet has no gains to expose
        yield law, module.Gains


def declare_parameters() -> tuple[Parameter, ...]:
    """Every parameter of the service: the core ones, then each law's gains, names unique."""
    from plant.scenario import scenario_names

    params = [*_core_parameters(len(scenario_names())), *_guard_parameters()]
    for law, gains_cls in _law_gains_classes():
        params.extend(gain_parameters(law, gains_cls))
    names = [p.name for p in params]
    duplicates = {n for n in names if names.count(n) > 1}
    if duplicates:
        raise ValueError(f"parameter names declared twice: {sorted(duplicates)}")
    return tuple(params)


@functools.cache
def _declared() -> tuple[tuple[Parameter, ...], Mapping[str, Parameter], Mapping[str, int]]:
    params = declare_parameters()
    return (
        params,
        MappingProxyType({p.name: p for p in params}),
        MappingProxyType({p.name: i for i, p in enumerate(params)}),
    )


def __getattr__(name: str) -> Any:
    """``PARAMETERS`` (every parameter, in index order), ``BY_NAME`` and ``INDEX``, declared on
    first use: declaring them imports every law (and compiles its kernels), which importing
    this module must not do."""
    tables = {"PARAMETERS": 0, "BY_NAME": 1, "INDEX": 2}
    if name in tables:
        return _declared()[tables[name]]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def parameters() -> tuple[Parameter, ...]:
    """Every declared parameter, in index order."""
    return _declared()[0]


def lookup(name: str) -> Parameter:
    """The declared parameter of that name, or ParamRejected (DOES_NOT_EXIST)."""
    try:
        return _declared()[1][name]
    except KeyError:
        raise ParamRejected(f"no parameter {name!r}", mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST) from None


@dataclass(frozen=True)
class ParamStore:
    """The current value of every declared parameter (immutable; writes make a new store)."""

    values: Mapping[str, Value]

    @classmethod
    def defaults(cls) -> ParamStore:
        return cls(MappingProxyType({p.name: p.default for p in parameters()}))

    def __getitem__(self, name: str) -> Value:
        return self.values[name]

    def with_value(self, name: str, value: Value) -> ParamStore:
        """A store with one value changed; raises ParamRejected (nothing changes) when refused.

        Writing FC_PRESET also loads that preset's gains into every gain parameter.
        """
        param = lookup(name)
        checked = param.check(value)
        changed = dict(self.values)
        changed[name] = checked
        if name == "FC_PRESET":
            changed.update(preset_gain_values(PRESETS[int(checked)], service_vehicle(changed)))
        return ParamStore(MappingProxyType(changed))

    def with_values(self, values: Mapping[str, Value]) -> ParamStore:
        """Several writes at once; all accepted or ParamRejected for the first refused."""
        store = self
        for name, value in values.items():
            store = store.with_value(name, value)
        return store

    def gains(self, law: str, base: Any) -> Any:
        """``base`` (a law's Gains) with every gain parameter of that law applied."""
        updates: dict[str, Any] = {}
        for p in parameters():
            if p.law != law or p.field is None:
                continue
            value = _from_param(p, float(self.values[p.name]))
            if not p.axes:
                updates[p.field] = value
                continue
            array = updates.get(p.field)
            if array is None:
                array = np.array(_leaf(base, tuple(p.field.split("."))), dtype=float)
                updates[p.field] = array
            array[list(p.axes)] = value
        gains = base
        for field_path, value in updates.items():
            gains = _replace_leaf(gains, tuple(field_path.split(".")), value)
        return gains


def gain_values(store: ParamStore, law: str) -> tuple[float, ...]:
    """The values of `law`'s gain parameters in `store` (what its controller is built from)."""
    return tuple(float(store[p.name]) for p in parameters() if p.law == law)


def service_vehicle(values: Mapping[str, Value] | ParamStore) -> NominalVehicle:
    """The vehicle the service flies, as its laws may know it: the thesis quad with the tilt
    limit FC_TILT_MAX of `values` (a store or its mapping). Its presets are built from it."""
    return dataclasses.replace(NominalVehicle(), tilt_max=math.radians(float(values["FC_TILT_MAX"])))


def preset_gain_values(preset: str, vehicle: NominalVehicle | None = None) -> dict[str, float]:
    """The gain parameters' values for a named preset on `vehicle` (the thesis one when None)."""
    values: dict[str, float] = {}
    for law, gains_cls in _law_gains_classes():
        gains = getattr(gains_cls, preset)(vehicle)
        for p in parameters():
            if p.law == law and p.field is not None:
                value = _gain_value(_leaf(gains, tuple(p.field.split("."))))
                if value is not None:  # a field the preset does not set numerically keeps its value
                    gain = _to_param(p, _group_value(value, p.axes))
                    values[p.name] = min(max(gain, p.min), p.max)
    return values


def load_params(path: str | Path) -> ParamStore:
    """The defaults with the values of a JSON parameter file applied (a missing file: defaults)."""
    path = Path(path)
    if not path.exists():
        return ParamStore.defaults()
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ParamFileError(f"cannot read parameter file {path}: {exc}") from None
    if not isinstance(data, dict):
        raise ParamFileError(f"parameter file {path} must hold a JSON object NAME: value")
    for name, value in data.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParamFileError(f"parameter file {path}: {name} must be a number, not {value!r}")
    try:
        preset_first = dict(sorted(data.items(), key=lambda item: item[0] != "FC_PRESET"))
        return ParamStore.defaults().with_values(preset_first)
    except (ParamRejected, TypeError) as exc:
        raise ParamFileError(f"parameter file {path}: {exc}") from None


def save_params(store: ParamStore, path: str | Path) -> None:
    """Write every value to a JSON file atomically (write a temporary file, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(dict(store.values), indent=1, sort_keys=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as handle:
            handle.write(text + "\n")
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
