"""The registry of control laws: name ↔ ``FC_CTRL`` id ↔ module (``interfaces.md``).

Every law module follows the contract of ``docs/architecture.md``: a frozen ``Gains`` with
``thesis(vehicle)`` / ``tuned(vehicle)`` (vehicle: `NominalVehicle`, default the thesis one) /
``select(idx)``, a frozen ``State``, ``initial_state(gains, inputs, previous_u)`` and a pure
``step(gains, state, inputs, dt) -> (State, U, LawDiagnostics)``.
"""

from __future__ import annotations

import importlib
from dataclasses import fields, replace
from types import ModuleType
from typing import Any, Protocol

import numpy as np

from fcservice.control.subsystems import AXES, SubsystemIndex, SubsystemInputs, axis_indices
from fcservice.control.types import LawDiagnostics, _readable_repr
from fcservice.control.vehicle import NominalVehicle

#: Law names in ``FC_CTRL`` order: the index is the parameter's value.
LAWS: tuple[str, ...] = ("pid", "bc", "fobc", "nnbc", "nnfobc", "afnn_dbc", "sosmc", "afcn_csosmc", "px4pid")

#: Preset names in ``FC_PRESET`` order.
PRESETS: tuple[str, ...] = ("thesis", "tuned")


class UnknownLawError(ValueError):
    """A law or preset name (or ``FC_CTRL`` id) that the library does not know."""


class GainError(ValueError):
    """A gain that is not finite or outside its allowed range."""


class LawModule(Protocol):
    """What a law module provides (checked by ``tests/fcservice/control/test_laws.py``)."""

    Gains: Any
    State: Any

    def initial_state(self, gains: Any, inputs: SubsystemInputs, previous_u: np.ndarray) -> Any: ...

    def step(
        self, gains: Any, state: Any, inputs: SubsystemInputs, dt: float
    ) -> tuple[Any, np.ndarray, LawDiagnostics]: ...


def law_id(name: str) -> int:
    """The ``FC_CTRL`` value of a law name."""
    try:
        return LAWS.index(name)
    except ValueError:
        raise UnknownLawError(f"unknown law {name!r}; choose one of {', '.join(LAWS)}") from None


def law_name(fc_ctrl: int) -> str:
    """The law name of an ``FC_CTRL`` value."""
    if not isinstance(fc_ctrl, (int, np.integer)) or not 0 <= fc_ctrl < len(LAWS):
        raise UnknownLawError(f"FC_CTRL must be an integer 0..{len(LAWS) - 1}, got {fc_ctrl!r}")
    return LAWS[int(fc_ctrl)]


def law_module(name: str) -> LawModule:
    """The module implementing a law, e.g. ``law_module("bc") is fcservice.control.bc``."""
    law_id(name)
    module: ModuleType = importlib.import_module(f"fcservice.control.{name}")
    return module


def preset_gains(name: str, preset: str, vehicle: NominalVehicle | None = None) -> Any:
    """The gains of a law for a named preset (``"thesis"`` or ``"tuned"``) on `vehicle` (the
    thesis vehicle when None): every preset derives its vehicle-bound numbers from it."""
    if preset not in PRESETS:
        raise UnknownLawError(f"unknown preset {preset!r}; choose one of {', '.join(PRESETS)}")
    return getattr(law_module(name).Gains, preset)(vehicle if vehicle is not None else NominalVehicle())


def select_axes(gains: Any, index: Any) -> Any:
    """``gains`` with every per-subsystem array field (last axis = subsystems) cut to ``index``.

    ``index`` is what ``subsystems.axis_indices`` takes (names, a slice, positions in AXES);
    scalar fields are kept. This is the shared body of every law's ``Gains.select``.
    """
    idx = axis_indices(index)
    changes = {}
    for f in fields(gains):
        value = getattr(gains, f.name)
        if isinstance(value, np.ndarray) and value.ndim >= 1 and value.shape[-1] == len(AXES):
            changes[f.name] = value[..., idx]
    return replace(gains, **changes)


class AxisGains:
    """Base of every law's frozen ``Gains``: arrays over AXES, cut to a subset with `select`."""

    def select(self, index: SubsystemIndex) -> Any:
        """The gains of a subset of AXES (names, slice or positions)."""
        return select_axes(self, index)

    __repr__ = _readable_repr


def gain_array(name: str, value: Any, *, positive: bool = True, finite: bool = True) -> np.ndarray:
    """A per-subsystem gain as a float array (..., n), checked finite (or, with
    ``finite=False``, not NaN: +inf switches a bound off) and > 0 (or >= 0).

    Every law's ``Gains.__post_init__`` normalises its fields through this.
    """
    array = np.array(value, dtype=float)
    if array.ndim == 0:
        array = np.full(len(AXES), float(array))
    if np.any(np.isnan(array)) or (finite and not np.all(np.isfinite(array))) or np.any(array == -np.inf):
        raise GainError(f"gain {name} must be {'finite' if finite else 'a number or +inf'}, got {array}")
    if positive and np.any(array <= 0.0):
        raise GainError(f"gain {name} must be > 0, got {array}")
    if not positive and np.any(array < 0.0):
        raise GainError(f"gain {name} must be >= 0, got {array}")
    array.setflags(write=False)
    return array
