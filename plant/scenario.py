"""Scenarios as data: the thesis's simulation cases (`scenarios.md`) and any a user adds.

A scenario is one TOML file: its references (what the service tracks), its initial state, the
rig, and the world the plant simulates (additive disturbances p_i(t), wind, parameter changes).
Both processes load the same file — the plant takes the world, the service the references —
so they agree on what is flown. The catalogue is `plant/scenarios/*.toml`; a path to a `.toml`
file works everywhere a name does.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, Mapping

import numpy as np
from numpy.typing import ArrayLike

from plant.catalogue import CATALOGUE, RIGS, scenario_names
from plant.signals import KINDS, Signal, SignalError

AXES = ("x", "y", "z", "roll", "pitch", "yaw")
PARAMETERS = ("mass", "ixx", "iyy", "izz", "rotor_efficiency")
REFERENCE_AXES = {"free": ("x", "y", "z", "yaw"), "gimbal": ("roll", "pitch", "yaw")}
_TOP_KEYS = {"name", "title", "chapter", "rig", "duration", "source", "initial", "reference",
             "disturbance", "wind", "change", "thesis"}


class ScenarioError(ValueError):
    """A scenario that does not exist or whose file is wrong; the message says where."""


@dataclass(frozen=True)
class InitialState:
    """Where the vehicle starts (in process) or is taken to before t = 0 (over MAVLink)."""

    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    euler: tuple[float, float, float] = (0.0, 0.0, 0.0)
    body_rates: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Disturbance:
    """An additive acceleration p_i(t) (m/s² or rad/s²) on each named subsystem (II.25)."""

    axes: tuple[str, ...]
    signal: Signal


@dataclass(frozen=True)
class Wind:
    """A physical disturbance: a force in the world frame [N] and a torque in the body frame [N m]."""

    force_world: tuple[Signal, Signal, Signal]
    torque_body: tuple[Signal, Signal, Signal]


@dataclass(frozen=True)
class ParameterChange:
    """A vehicle parameter multiplied by `factor` while t_from ≤ t < t_to (scenario time)."""

    what: str
    factor: float
    t_from: float = 0.0
    t_to: float = math.inf
    rotor: int | None = None  # 1..4, for rotor_efficiency


@dataclass(frozen=True)
class Multipliers:
    """Factors on the nominal vehicle parameters at some scenario times (1 where none applies)."""

    mass: np.ndarray              # (...)
    inertia: np.ndarray           # (..., 3): I_x, I_y, I_z
    rotor_efficiency: np.ndarray  # (..., 4)


@dataclass(frozen=True)
class Scenario:
    """One scenario. The world methods take a scenario time or an array of them.

    Before scenario time 0 none of the world applies (the vehicle is taken to its start).
    """

    name: str
    title: str
    chapter: int
    rig: str
    duration: float
    initial: InitialState
    references: Mapping[str, Signal]
    disturbances: tuple[Disturbance, ...] = ()
    winds: tuple[Wind, ...] = ()
    changes: tuple[ParameterChange, ...] = ()
    thesis: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    source: str = ""

    def reference(self, axis: str, t: Any) -> tuple[Any, Any, Any]:
        """(y_d, ẏ_d, ÿ_d) of one axis; an axis the scenario does not name is held at 0."""
        return self.references.get(axis, _ZERO).evaluate(t)

    def accelerations(self, t: ArrayLike) -> np.ndarray:
        """The additive disturbances p_i(t) summed, shape t.shape + (6,) over AXES."""
        t = np.asarray(t, dtype=float)
        total = np.zeros(t.shape + (len(AXES),))
        for disturbance in self.disturbances:
            value = disturbance.signal.evaluate(t)[0]
            for axis in disturbance.axes:
                total[..., AXES.index(axis)] += value
        return np.where((t >= 0.0)[..., None], total, 0.0)

    def wind(self, t: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """(force in W [N], torque in B [N m]) of all winds, each shape t.shape + (3,)."""
        t = np.asarray(t, dtype=float)
        force = np.zeros(t.shape + (3,))
        torque = np.zeros(t.shape + (3,))
        for wind in self.winds:
            force += np.stack([np.asarray(s(t)) for s in wind.force_world], axis=-1)
            torque += np.stack([np.asarray(s(t)) for s in wind.torque_body], axis=-1)
        started = (t >= 0.0)[..., None]
        return np.where(started, force, 0.0), np.where(started, torque, 0.0)

    def multipliers(self, t: ArrayLike) -> Multipliers:
        """The parameter changes in force at scenario time(s) t."""
        t = np.asarray(t, dtype=float)
        mass = np.ones(t.shape)
        inertia = np.ones(t.shape + (3,))
        efficiency = np.ones(t.shape + (4,))
        for change in self.changes:
            factor = np.where((t >= 0.0) & (t >= change.t_from) & (t < change.t_to),
                              change.factor, 1.0)
            if change.what == "mass":
                mass = mass * factor
            elif change.what == "rotor_efficiency":
                efficiency[..., change.rotor - 1] *= factor
            else:
                inertia[..., ("ixx", "iyy", "izz").index(change.what)] *= factor
        return Multipliers(mass=mass, inertia=inertia, rotor_efficiency=efficiency)


_ZERO = Signal()


def scenario_index(name: str) -> int:
    names = scenario_names()
    if name not in names:
        raise ScenarioError(_unknown(name))
    return names.index(name)


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A scenario by catalogue name (`iv-eight`) or by path to a TOML file."""
    return _load(str(name_or_path))


@lru_cache(maxsize=64)
def _load(name_or_path: str) -> Scenario:
    path = Path(name_or_path)
    if path.suffix != ".toml":
        path = CATALOGUE / f"{name_or_path}.toml"
        if not path.is_file():
            raise ScenarioError(_unknown(name_or_path))
    elif not path.is_file():
        raise ScenarioError(f"scenario file {name_or_path} does not exist")
    try:
        with path.open("rb") as handle:
            data = tomllib.load(handle)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    try:
        return _parse(data, default_name=path.stem)
    except (ScenarioError, SignalError, TypeError, ValueError) as exc:
        raise ScenarioError(f"{path}: {exc}") from None


def _unknown(name: str) -> str:
    return f"unknown scenario {name!r}; known: {', '.join(scenario_names())} (or a path to a .toml file)"


def _parse(data: Mapping[str, Any], default_name: str) -> Scenario:
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise ScenarioError(f"unknown key(s) {', '.join(sorted(unknown))}")
    rig = data.get("rig", "free")
    if rig not in RIGS:
        raise ScenarioError(f"rig must be one of {', '.join(RIGS)}, not {rig!r}")
    duration = _number("duration", data.get("duration", 60.0))
    if not duration > 0:
        raise ScenarioError(f"duration must be a positive number of seconds, not {duration}")

    references = {}
    allowed_axes = REFERENCE_AXES[rig]
    for axis, spec in _table("reference", data.get("reference", {})).items():
        if axis not in allowed_axes:
            raise ScenarioError(
                f"reference axis {axis!r} is not one of {', '.join(allowed_axes)} on the {rig} rig")
        references[axis] = _signal(f"reference.{axis}", spec)

    disturbances = []
    for k, table in enumerate(_tables("disturbance", data.get("disturbance", []))):
        axes = tuple(table.get("axes", ()))
        bad = [a for a in axes if a not in AXES]
        if not axes or bad:
            raise ScenarioError(f"disturbance axes must be a non-empty subset of {', '.join(AXES)}")
        if "signal" not in table:
            raise ScenarioError(f"disturbance[{k}] has no signal")
        disturbances.append(Disturbance(axes=axes, signal=_signal(f"disturbance[{k}].signal", table["signal"])))

    winds = []
    for k, table in enumerate(_tables("wind", data.get("wind", []))):
        signals = {}
        for part in ("force", "torque"):
            specs = table.get(part, [0.0, 0.0, 0.0])
            if not isinstance(specs, list) or len(specs) != 3:
                raise ScenarioError(f"wind[{k}].{part} is a list of three signals (x, y, z), not {specs!r}")
            signals[part] = tuple(_signal(f"wind[{k}].{part}[{i}]", s) for i, s in enumerate(specs))
        winds.append(Wind(force_world=signals["force"], torque_body=signals["torque"]))  # type: ignore[arg-type]

    changes = []
    for k, table in enumerate(_tables("change", data.get("change", []))):
        what = table.get("what")
        if what not in PARAMETERS:
            raise ScenarioError(f"change 'what' must be one of {', '.join(PARAMETERS)}, not {what!r}")
        rotor = table.get("rotor")
        if (what == "rotor_efficiency") != (rotor is not None) or rotor not in (None, 1, 2, 3, 4):
            raise ScenarioError("rotor_efficiency changes name a rotor 1..4; other changes name none")
        if "factor" not in table:
            raise ScenarioError(f"change[{k}] has no factor")
        factor = _number(f"change[{k}].factor", table["factor"])
        if not (factor > 0 or (what == "rotor_efficiency" and factor >= 0)):
            raise ScenarioError(f"change factor must be positive, not {factor}")
        changes.append(ParameterChange(what=what, factor=factor,
                                       t_from=_number(f"change[{k}].t_from", table.get("t_from", 0.0)),
                                       t_to=_number(f"change[{k}].t_to", table.get("t_to", math.inf), finite=False),
                                       rotor=rotor))

    initial = _table("initial", data.get("initial", {}))
    unknown = set(initial) - {"position", "velocity", "euler", "body_rates"}
    if unknown:
        raise ScenarioError(f"unknown initial key(s) {', '.join(sorted(unknown))}")
    initial_state = InitialState(**{k: _vector3(k, v) for k, v in initial.items()})
    if not references:
        raise ScenarioError(f"no [reference] table: a scenario says what is tracked "
                            f"({', '.join(allowed_axes)} on the {rig} rig)")
    chapter = data.get("chapter", 0)
    if isinstance(chapter, bool) or not isinstance(chapter, int):
        raise ScenarioError(f"chapter must be a whole number, not {chapter!r}")

    return Scenario(
        name=str(data.get("name", default_name)),
        title=str(data.get("title", default_name)),
        chapter=chapter,
        rig=rig,
        duration=duration,
        initial=initial_state,
        references=references,
        disturbances=tuple(disturbances),
        winds=tuple(winds),
        changes=tuple(changes),
        thesis={law: dict(cells) for law, cells in data.get("thesis", {}).items()},
        source=str(data.get("source", "")),
    )


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _number(where: str, value: Any, finite: bool = True) -> float:
    """A TOML number, or ScenarioError naming the field."""
    if not _is_number(value) or (finite and not math.isfinite(value)) or math.isnan(value):
        raise ScenarioError(f"{where} must be a {'finite ' if finite else ''}number, not {value!r}")
    return float(value)


def _table(where: str, value: Any) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise ScenarioError(f"{where} must be a table ([{where}]), not {value!r}")
    return value


def _tables(where: str, value: Any) -> list[Mapping[str, Any]]:
    if not isinstance(value, list) or not all(isinstance(item, Mapping) for item in value):
        raise ScenarioError(f"{where} must be an array of tables ([[{where}]]), not {value!r}")
    return value


def _signal(where: str, spec: Any) -> Signal:
    """A signal from its TOML value — a number, a table or a list of tables — or ScenarioError
    naming the field (`reference.z`) and what is wrong with it."""
    terms = [spec] if isinstance(spec, Mapping) else spec
    if _is_number(spec):
        terms = []
    elif not isinstance(terms, list) or not all(isinstance(t, Mapping) for t in terms):
        raise ScenarioError(f"{where} must be a number, a table or a list of tables, not {spec!r}")
    for term in terms:
        kind = term.get("kind")
        if kind not in KINDS:
            raise ScenarioError(f"{where}: unknown kind {kind!r} (kinds: {', '.join(KINDS)})"
                                if kind is not None else f"{where}: a term needs a kind ({', '.join(KINDS)})")
    try:
        return Signal.from_toml(spec)
    except (SignalError, TypeError, ValueError) as exc:
        raise ScenarioError(f"{where}: {exc}") from None


def _vector3(key: str, value: Any) -> tuple[float, float, float]:
    if not isinstance(value, list) or len(value) != 3 or not all(_is_number(v) and math.isfinite(v) for v in value):
        raise ScenarioError(f"initial.{key} must be three finite numbers, not {value!r}")
    return tuple(float(v) for v in value)  # type: ignore[return-value]
