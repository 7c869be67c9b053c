"""Campaign files: laws × scenarios × vehicles × N sampled runs, as TOML (see `robustness.toml`).

Every uncertain quantity is a *distribution*: a number (held), or a table with exactly one of

    uniform = [low, high]      normal = [mean, sd]      integers = [low, high] (inclusive)
    factor = [low, high]       (a uniform multiplier on the vehicle's nominal value)

The sampled dimensions, in the fixed order of `DIMENSIONS`, make one point of the unit cube per
run: a scrambled Sobol sequence (``sampling = "sobol"``), a Latin hypercube (``"lhs"``), both
from `scipy.stats.qmc` seeded by the campaign seed, or independent uniforms (``"random"``).
Each laws × scenarios × vehicles cell flies the same N points (common random numbers: the laws
are compared on the same vehicles). Run i is therefore fixed by (campaign, i, seed): its point,
and the seed of its noise streams, derived from (seed, i) alone.

A mistake in the file is one `CampaignError` line naming the field.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import warnings
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from fcservice.campaign.flight import RunSpec
from fcservice.control.cascade import OUTPUTS
from fcservice.control.laws import LAWS
from fcservice.errors import UserError
from plant.batch import RunWorld, StuckRotor, loss_of_effectiveness
from plant.batch_sensors import SensorSpec
from plant.batch_wind import DrydenSpec
from plant.params import ParameterError, VehicleParams
from plant.scenario import InitialState, Scenario, ScenarioError, load_scenario

__all__ = ["Campaign", "CampaignError", "DIMENSIONS", "Distribution", "load_campaign", "shipped"]

SAMPLINGS = ("sobol", "lhs", "random")
FAULTS = ("none", "loss", "stuck")
_KINDS = ("uniform", "normal", "integers", "factor")

#: Every quantity a campaign can sample: (section, key). The vehicle's are factors on its
#: nominal value (`inertia` scales ixx, iyy, izz together), except `drag_coefficient`, which is
#: added [N s/m]. Units: wind w20 [m/s] (mean wind at 20 ft), direction [rad], drag [N s/m]
#: (gust force per m/s), altitude [m]; sensors in m, m/s, rad, rad/s, delay in control periods;
#: loop latency and jitter [s]; initial offsets [m] and yaw [rad]; fault rotor 1..4, loss in
#: [0, 1] (of the rotor's thrust, from t_from [s]; a stuck rotor ignores `loss`).
DIMENSIONS: tuple[tuple[str, str], ...] = (
    ("vehicle", "mass"), ("vehicle", "inertia"), ("vehicle", "arm_length"),
    ("vehicle", "thrust_coefficient"), ("vehicle", "torque_coefficient"),
    ("vehicle", "motor_time_constant"), ("vehicle", "drag_coefficient"),
    ("wind", "w20"), ("wind", "direction"), ("wind", "drag"), ("wind", "altitude"),
    ("sensors", "position_noise"), ("sensors", "velocity_noise"), ("sensors", "attitude_noise"),
    ("sensors", "rate_noise"), ("sensors", "rate_bias"), ("sensors", "delay"),
    ("loop", "latency"), ("loop", "jitter"),
    ("initial", "x"), ("initial", "y"), ("initial", "z"), ("initial", "yaw"),
    ("fault", "rotor"), ("fault", "loss"), ("fault", "t_from"),
)
_DEFAULTS = {("vehicle", "drag_coefficient"): 0.0, ("wind", "w20"): 0.0, ("wind", "direction"): 0.0, ("wind", "drag"): 0.3,
             ("wind", "altitude"): 2.0, ("fault", "rotor"): 1.0, ("fault", "loss"): 0.0,
             ("fault", "t_from"): 0.0}
_VEHICLE_FIELDS = {f.name for f in dataclasses.fields(VehicleParams)} - {"rotor_efficiency"}
_TOP = {"name", "title", "laws", "scenarios", "vehicles", "output", "samples", "seed", "sampling",
        "duration", "chunk", "rate", *{section for section, _ in DIMENSIONS}}


class CampaignError(UserError):
    """A campaign file that cannot be flown; the message names the file and the field."""


@dataclass(frozen=True)
class Distribution:
    """One sampled (or held) quantity: `kind` in `_KINDS` or "constant", and its two numbers."""

    kind: str
    a: float
    b: float = 0.0

    def value(self, u: float, nominal: float = 1.0) -> float:
        """The quantity at unit-cube coordinate `u` ∈ [0, 1)."""
        if self.kind == "constant":
            return self.a
        if self.kind == "normal":
            from scipy.stats import norm
            return float(self.a + self.b * norm.ppf(min(max(u, 1e-12), 1.0 - 1e-12)))
        if self.kind == "integers":
            return float(min(math.floor(self.a + u * (self.b - self.a + 1)), self.b))
        value = self.a + u * (self.b - self.a)
        return value * nominal if self.kind == "factor" else value

    @property
    def sampled(self) -> bool:
        return self.kind != "constant"


@dataclass(frozen=True)
class Campaign:
    """A parsed campaign file (`load_campaign`)."""

    name: str
    title: str
    laws: tuple[str, ...]
    scenarios: tuple[str, ...]
    vehicles: Mapping[str, VehicleParams]
    output: str
    samples: int
    seed: int
    sampling: str
    duration: float | None
    chunk: int
    rate_hz: float
    fault: str
    distributions: Mapping[tuple[str, str], Distribution]
    source: str = ""
    _points: dict[str, np.ndarray] = field(default_factory=dict, repr=False, compare=False)

    @property
    def sampled(self) -> tuple[tuple[str, str], ...]:
        """The dimensions that vary, in `DIMENSIONS` order: the columns of a point."""
        return tuple(d for d in DIMENSIONS if self.distributions[d].sampled)

    def points(self) -> np.ndarray:
        """The N points of the unit cube (N, len(sampled)), the same on every call."""
        if "all" not in self._points:
            d, n = len(self.sampled), self.samples
            if d == 0:
                points = np.zeros((n, 0))
            elif self.sampling == "random":
                points = np.stack([np.random.default_rng([self.seed, i]).random(d) for i in range(n)])
            else:
                from scipy.stats import qmc
                engine = (qmc.Sobol(d, scramble=True, seed=self.seed) if self.sampling == "sobol"
                          else qmc.LatinHypercube(d, seed=self.seed))
                with warnings.catch_warnings():   # Sobol's balance wants n = 2^k; any n is still low-discrepancy
                    warnings.filterwarnings("ignore", message=".*balance properties.*")
                    points = engine.random(n)
            self._points["all"] = points
        return self._points["all"]

    def run_seed(self, index: int) -> int:
        """The seed of run `index`'s noise streams (sensors, gusts, latency): from (seed, index)."""
        return int(np.random.SeedSequence([self.seed, index]).generate_state(1)[0])

    def values(self, index: int) -> dict[str, float]:
        """Run `index`'s sampled quantities as ``section.key`` → value (the vehicle's as factors)."""
        point = self.points()[index]
        return {f"{s}.{k}": self.distributions[(s, k)].value(float(u)) for (s, k), u in zip(self.sampled, point)}

    def run(self, scenario: Scenario, vehicle: str, index: int) -> RunSpec:
        """The `RunSpec` of run `index` of `scenario` on `vehicle`."""
        point = dict(zip(self.sampled, self.points()[index].tolist()))

        def get(section: str, key: str) -> float:
            return self.distributions[(section, key)].value(point.get((section, key), 0.5))

        nominal = self.vehicles[vehicle]
        inertia = get("vehicle", "inertia")
        params = dataclasses.replace(
            nominal, mass=nominal.mass * get("vehicle", "mass"), ixx=nominal.ixx * inertia,
            iyy=nominal.iyy * inertia, izz=nominal.izz * inertia,
            arm_length=nominal.arm_length * get("vehicle", "arm_length"),
            thrust_coefficient=nominal.thrust_coefficient * get("vehicle", "thrust_coefficient"),
            torque_coefficient=nominal.torque_coefficient * get("vehicle", "torque_coefficient"),
            motor_time_constant=nominal.motor_time_constant * get("vehicle", "motor_time_constant"),
            drag_coefficient=nominal.drag_coefficient + get("vehicle", "drag_coefficient"))
        world_scenario, stuck = scenario, None
        rotor, t_from = int(get("fault", "rotor")), get("fault", "t_from")
        if self.fault == "loss":
            world_scenario = loss_of_effectiveness(scenario, rotor, get("fault", "loss"), t_from)
        elif self.fault == "stuck":
            stuck = StuckRotor(rotor, t_from)
        w20 = get("wind", "w20")
        gusts = (DrydenSpec(w20=w20, direction=get("wind", "direction"), altitude=get("wind", "altitude"),
                            drag=get("wind", "drag")) if w20 > 0.0 else None)
        base = scenario.initial
        offset = (get("initial", "x"), get("initial", "y"), get("initial", "z"))
        initial = InitialState(position=tuple(p + o for p, o in zip(base.position, offset)),  # type: ignore[arg-type]
                               velocity=base.velocity,
                               euler=(base.euler[0], base.euler[1], base.euler[2] + get("initial", "yaw")),
                               body_rates=base.body_rates)
        sensors = SensorSpec(*(get("sensors", k) for k in ("position_noise", "velocity_noise", "attitude_noise",
                                                           "rate_noise", "rate_bias")),
                             delay=int(get("sensors", "delay")))
        return RunSpec(RunWorld(params, world_scenario, gusts, stuck, initial), sensors,
                       latency=get("loop", "latency"), jitter=get("loop", "jitter"), seed=self.run_seed(index))


def _distribution(where: str, value: Any) -> Distribution:
    if isinstance(value, bool):
        raise CampaignError(f"{where}: a number or a distribution table, not {value!r}")
    if isinstance(value, (int, float)):
        if not math.isfinite(value):
            raise CampaignError(f"{where}: must be finite, not {value}")
        return Distribution("constant", float(value))
    if not isinstance(value, Mapping) or len(value) != 1:
        raise CampaignError(f"{where}: a number or a table with one of {', '.join(_KINDS)}")
    (kind, pair), = value.items()
    if kind not in _KINDS:
        raise CampaignError(f"{where}: unknown distribution {kind!r}; use one of {', '.join(_KINDS)}")
    if (not isinstance(pair, list) or len(pair) != 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in pair)):
        raise CampaignError(f"{where}.{kind}: two finite numbers [a, b], not {pair!r}")
    a, b = float(pair[0]), float(pair[1])
    if kind == "normal" and b < 0.0:
        raise CampaignError(f"{where}.normal: the standard deviation {b} is negative")
    if kind != "normal" and b < a:
        raise CampaignError(f"{where}.{kind}: low {a} is above high {b}")
    return Distribution(kind, a, b)


def _table(data: Mapping[str, Any], key: str, source: str) -> Mapping[str, Any]:
    value = data.get(key, {})
    if not isinstance(value, Mapping):
        raise CampaignError(f"{source}: {key} must be a table")
    return value


def _check_ranges(distributions: Mapping[tuple[str, str], Distribution], source: str) -> None:
    """Bounds a sampled value must respect whatever the point (checked on the distribution)."""
    def low_high(d: Distribution) -> tuple[float, float]:
        return (-math.inf, math.inf) if d.kind == "normal" else (d.a, d.a if d.kind == "constant" else d.b)

    for (section, key), d in distributions.items():
        low, high = low_high(d)
        where = f"{source}: {section}.{key}"
        if section == "vehicle" and (low < 0.0 or low == 0.0 and key != "drag_coefficient"):
            raise CampaignError(f"{where}: must stay positive (a normal is unbounded: use uniform)")
        if section in ("sensors", "loop") and low < 0.0:
            raise CampaignError(f"{where}: must not be negative")
        if (section, key) == ("fault", "rotor") and (d.kind not in ("constant", "integers") or low < 1 or high > 4
                                                     or low != int(low) or high != int(high)):
            raise CampaignError(f"{where}: a rotor 1..4 (a number or integers = [a, b])")
        if (section, key) == ("sensors", "delay") and d.kind not in ("constant", "integers"):
            raise CampaignError(f"{where}: a whole number of control periods (a number or integers = [a, b])")
        if (section, key) == ("fault", "loss") and not (0.0 <= low and high <= 1.0):
            raise CampaignError(f"{where}: a loss of effectiveness in [0, 1]")
        if (section, key) in (("wind", "w20"), ("wind", "drag"), ("fault", "t_from")) and low < 0.0:
            raise CampaignError(f"{where}: must not be negative")


def parse_campaign(data: Mapping[str, Any], source: str) -> Campaign:
    """A `Campaign` from a TOML document's data (`source` names it in errors)."""
    unknown = sorted(set(data) - _TOP)
    if unknown:
        raise CampaignError(f"{source}: unknown key {unknown[0]!r}")

    def names(key: str, known: tuple[str, ...] | None) -> tuple[str, ...]:
        value = data.get(key)
        if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
            raise CampaignError(f"{source}: {key} must be a non-empty list of names")
        for name in value:
            if known is not None and name not in known:
                raise CampaignError(f"{source}: {key}: unknown {name!r}; known: {', '.join(known)}")
        return tuple(value)

    laws = names("laws", LAWS)
    scenarios = names("scenarios", None)
    for name in scenarios:
        try:
            scenario = load_scenario(name)
        except ScenarioError as exc:
            raise CampaignError(f"{source}: scenarios: {exc}") from None
        if scenario.rig != "free":
            raise CampaignError(f"{source}: scenarios: {name!r} is on the gimbal rig; campaigns fly free flight")

    def number(key: str, default: Any, kind: type, low: float) -> Any:
        value = data.get(key, default)
        if value is None:
            return None
        if isinstance(value, bool) or not isinstance(value, (int, float)) or (kind is int and value != int(value)):
            raise CampaignError(f"{source}: {key} must be {'a whole number' if kind is int else 'a number'}, not {value!r}")
        if not (math.isfinite(value) and value >= low):
            raise CampaignError(f"{source}: {key} must be at least {low:g}, not {value!r}")
        return kind(value)

    vehicles: dict[str, VehicleParams] = {}
    for vehicle, fields in _table(data, "vehicles", source).items():
        if not isinstance(fields, Mapping):
            raise CampaignError(f"{source}: vehicles.{vehicle} must be a table of VehicleParams fields")
        bad = sorted(set(fields) - _VEHICLE_FIELDS)
        if bad:
            raise CampaignError(f"{source}: vehicles.{vehicle}: unknown parameter {bad[0]!r}")
        try:
            vehicles[vehicle] = VehicleParams(**{k: float(v) for k, v in fields.items()})
        except (ParameterError, TypeError, ValueError) as exc:
            raise CampaignError(f"{source}: vehicles.{vehicle}: {exc}") from None
    if not vehicles:
        vehicles["nominal"] = VehicleParams()

    distributions: dict[tuple[str, str], Distribution] = {}
    sections = {section for section, _ in DIMENSIONS}
    for section in sections:
        table = dict(_table(data, section, source))
        kind = table.pop("kind", "none") if section == "fault" else None
        if section == "fault" and kind not in FAULTS:
            raise CampaignError(f"{source}: fault.kind must be one of {', '.join(FAULTS)}, not {kind!r}")
        keys = {key for s, key in DIMENSIONS if s == section}
        bad = sorted(set(table) - keys)
        if bad:
            raise CampaignError(f"{source}: {section}: unknown key {bad[0]!r}; known: {', '.join(sorted(keys))}")
    fault = _table(data, "fault", source).get("kind", "none")
    for section, key in DIMENSIONS:
        default = _DEFAULTS.get((section, key), 1.0 if section == "vehicle" else 0.0)
        value = _table(data, section, source).get(key, default)
        distributions[(section, key)] = _distribution(f"{source}: {section}.{key}", value)
    _check_ranges(distributions, source)

    output = data.get("output", "torque")
    if output not in OUTPUTS:
        raise CampaignError(f"{source}: output must be one of {', '.join(OUTPUTS)}, not {output!r}")
    sampling = data.get("sampling", "sobol")
    if sampling not in SAMPLINGS:
        raise CampaignError(f"{source}: sampling must be one of {', '.join(SAMPLINGS)}, not {sampling!r}")
    return Campaign(
        name=str(data.get("name", Path(source).stem)), title=str(data.get("title", "")),
        laws=laws, scenarios=scenarios, vehicles=vehicles, output=output,
        samples=number("samples", 100, int, 1), seed=number("seed", 0, int, 0), sampling=sampling,
        duration=number("duration", None, float, 0.004), chunk=number("chunk", 250, int, 1),
        rate_hz=number("rate", 250.0, float, 1.0), fault=fault, distributions=distributions, source=source)


def load_campaign(path: str | Path) -> Campaign:
    """A campaign from a TOML file, or a shipped one by name (`shipped`)."""
    text_path = Path(path)
    if text_path.suffix != ".toml":
        text_path = shipped(str(path))
    if not text_path.is_file():
        raise CampaignError(f"campaign file {path} does not exist")
    try:
        data = tomllib.loads(text_path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise CampaignError(f"{text_path}: not valid TOML: {exc}") from None
    return parse_campaign(data, str(text_path))


def shipped(name: str) -> Path:
    """The path of a campaign shipped in `fcservice/campaigns` (``robustness``...)."""
    return Path(str(resources.files("fcservice") / "campaigns" / f"{name}.toml"))
