"""`fcservice sim`: one scenario × law in one process, no MAVLink, the same code as a flight.

The loop is the MAVLink flight without its transport: each control period the vehicle's state
goes into `fcservice.control.cascade.FlightController` with the scenario's reference
(`fcservice.guidance`), its `Command` becomes the setpoint the service sends (`fcservice.setpoint`, the
one boundary both use), and `plant.autopilot.core.AutopilotCore` — the plant's own inner loop, mixer and
simulator — flies it for one period. As in the thesis, the scenario starts in its initial state
with the law active at t = 0 (scenarios.md, "Scenario time over MAVLink").

The run is deterministic: nothing in the loop draws random numbers, so the recorded ``seed``
is ``None`` and the same settings give the same flight bit for bit.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import dataclasses
import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fcservice.control.cascade import OUTPUTS, FlightController
from fcservice.control.laws import LAWS, PRESETS, UnknownLawError, law_id, law_module, preset_gains
from fcservice.control.types import ControlInputError, VehicleState
from fcservice.control.vehicle import NominalVehicle
from fcservice.errors import UserError
from fcservice.evaluation.metrics import (
    DIVERGED_HOLD_TIME,
    compute_metrics,
    outside_envelope,
    wrapped_errors,
)
from fcservice.evaluation.vehicles import nominal_vehicle
from fcservice.evaluation.report import (
    FLIGHT_FILE,
    RUN_FILE,
    format_metrics,
    metrics_document,
    save_flight_log,
    write_report,
)
from fcservice.flightlog import FlightLog, tick_sample
from fcservice.guidance import reference_series
from fcservice.setpoint import THRUST_LIMITS, Setpoint, command_to_setpoint
from plant.autopilot.core import AutopilotCore
from plant.autopilot.setpoints import AttitudeSetpoint, TorqueSetpoint
from plant.frames import quat_to_euler
from plant.autopilot.attitude_loop import AttitudeLoopGains
from plant.params import ParameterError, VehicleParams, load_vehicle, vehicle_names
from plant.scenario import CATALOGUE, Scenario, ScenarioError, load_scenario
from plant.simulator import PlantInputError, Simulator

__all__ = ["RunSettings", "simulate", "simulate_settings", "save_run", "plant_setpoint",
           "scenario_sha256", "law_sha256", "configure", "run"]

MODELS = ("newton-euler", "thesis")


@dataclass(frozen=True)
class RunSettings:
    """Everything that defines an in-process run (saved as ``run.json`` beside its results)."""

    scenario: str
    law: str
    preset: str = "tuned"
    output: str = "torque"
    rate_hz: float = 250.0
    physics_dt: float = 1e-3
    model: str = "newton-euler"
    duration: float | None = None  # None: the scenario's own
    seed: int | None = None  # the loop is deterministic; kept so every record has the field
    vehicle: str = "thesis"  # a name of plant/vehicles or a .toml path: flown and told to the laws
    attitude_bandwidth: float | None = None  # [rad/s] of fcplant's attitude loop; None: its default


def plant_setpoint(setpoint: Setpoint) -> AttitudeSetpoint | TorqueSetpoint:
    """The plant inner loop's setpoint for the service's normalised one: the MAVLink message
    without its transport (the frame conversion there is an exact inverse pair)."""
    if setpoint.torque is not None:
        return TorqueSetpoint(setpoint.torque, setpoint.thrust)
    assert setpoint.attitude is not None and setpoint.body_rates is not None
    return AttitudeSetpoint(setpoint.attitude, setpoint.thrust, setpoint.body_rates)


def _check(settings: RunSettings) -> None:
    if settings.law not in LAWS:
        raise UserError(f"unknown law {settings.law!r}; choose one of {', '.join(LAWS)}")
    if settings.preset not in PRESETS:
        raise UserError(f"unknown preset {settings.preset!r}; choose one of {', '.join(PRESETS)}")
    if settings.output not in OUTPUTS:
        raise UserError(f"unknown output {settings.output!r}; choose one of {', '.join(OUTPUTS)}")
    if settings.model not in MODELS:
        raise UserError(f"unknown model {settings.model!r}; choose one of {', '.join(MODELS)}")
    if not (math.isfinite(settings.rate_hz) and 1.0 <= settings.rate_hz <= 1.0 / settings.physics_dt):
        raise UserError(f"rate must be between 1 Hz and the physics rate {1.0 / settings.physics_dt:g} Hz")
    if settings.duration is not None and not (settings.duration > 0 and math.isfinite(settings.duration)):
        raise UserError(f"duration must be a positive number of seconds, not {settings.duration}")
    bandwidth = settings.attitude_bandwidth
    if bandwidth is not None and not (math.isfinite(bandwidth) and bandwidth > 0):
        raise UserError(f"attitude bandwidth must be a positive number of rad/s, not {bandwidth}")
    _vehicle(settings.vehicle)


def _vehicle(name_or_path: str) -> VehicleParams:
    try:
        return load_vehicle(name_or_path)
    except ParameterError as exc:
        raise UserError(str(exc)) from None


_ENVELOPE_BLOCK = 250   # samples checked against the envelope at once (vectorised)


class _EnvelopeWatch:
    """The divergence rule over the samples flown so far, checked a block at a time.

    A run has diverged at the first sample whose error has stayed outside the envelope of
    `fcservice.evaluation.metrics` for `DIVERGED_HOLD_TIME`. Checking a block of samples at once
    flies at most a block past that sample; the samples up to it are the same, and the run is
    cut there.
    """

    def __init__(self, t: np.ndarray, y_ref: np.ndarray, y: np.ndarray) -> None:
        self._t, self._y_ref, self._y = t, y_ref, y
        self.checked = 0                           # samples [0, checked) passed the rule
        self._outside_since: float | None = None   # time the error left the envelope

    def stop(self, until: int) -> int | None:
        """Check samples up to `until`: how many to keep if the run diverged among them."""
        start = self.checked
        outside = outside_envelope(wrapped_errors(self._y_ref[start:until], self._y[start:until]))
        for k, (flag, t) in enumerate(zip(outside.tolist(), self._t[start:until].tolist()), start):
            if not flag:
                self._outside_since = None
            elif self._outside_since is None:
                self._outside_since = t
            elif t - self._outside_since >= DIVERGED_HOLD_TIME:
                self.checked = k + 1
                return k + 1
        self.checked = max(until, start)
        return None


def _load(scenario: str | Scenario) -> Scenario:
    if isinstance(scenario, Scenario):
        return scenario
    try:
        return load_scenario(scenario)
    except ScenarioError as exc:
        raise UserError(str(exc)) from None


def simulate(scenario: str | Scenario, law: str, preset: str = "tuned", output: str = "torque",
             rate_hz: float = 250.0, physics_dt: float = 1e-3, model: str = "newton-euler",
             duration: float | None = None, params: VehicleParams | None = None,
             attitude_bandwidth: float | None = None, told: NominalVehicle | None = None) -> FlightLog:
    """Fly `scenario` with `law` in process and return its `FlightLog` (control-rate samples).

    `params`: the vehicle flown (the thesis's by default); the laws are given its nominal
    parameters (`fcservice.evaluation.vehicles.nominal_vehicle`), so their presets are its —
    or `told`, the vehicle the laws believe they fly (a campaign's nominal vehicle, when
    `params` is one of its uncertain samples).
    `attitude_bandwidth` [rad/s]: the plant's attitude loop placed there
    (`AttitudeLoopGains.with_bandwidth`; None: the plant's default, ≈ 6.4 rad/s).

    On the gimbal rig (chapter III) only the attitude laws run, in torque output; the position
    columns of ``y_ref`` and ``u`` are NaN there. The run stops early, with
    ``meta["diverged"] = True``, once the state is not finite or the tracking error has stayed
    outside the envelope of `fcservice.evaluation.metrics` for its hold time — a diverged run
    costs little and its log shows the departure.
    """
    scenario = _load(scenario)
    settings = RunSettings(scenario=scenario.name, law=law, preset=preset, output=output,
                           rate_hz=rate_hz, physics_dt=physics_dt, model=model, duration=duration)
    _check(settings)
    gimbal = scenario.rig == "gimbal"
    params = params if params is not None else VehicleParams()
    simulator = Simulator(params, scenario, model=model, dt=physics_dt)
    # Rotors already at hover speed: the thesis's vehicle has no motor spin-up, and the law is
    # active from t = 0 (a start on the ground then lifts off as soon as thrust exceeds weight).
    simulator.reset(rotor_speeds=np.full(4, simulator.params.hover_rotor_speed))
    inner_loop = AttitudeLoopGains() if attitude_bandwidth is None else AttitudeLoopGains().with_bandwidth(
        attitude_bandwidth, params.motor_time_constant)
    core = AutopilotCore(simulator, control_period=1.0 / rate_hz, gains=inner_loop)
    core.set_armed(True)
    simulator.start_scenario(0.0)
    vehicle = told if told is not None else nominal_vehicle(params)
    controller = FlightController(law=law, output=output, preset=preset, rate_hz=rate_hz, vehicle=vehicle)

    n = int(round((duration if duration is not None else scenario.duration) * rate_hz))
    t = np.arange(n) / rate_hz
    y = np.full((n, 6), np.nan)
    y_ref = np.full((n, 6), np.nan)
    u = np.full((n, 6), np.nan)
    clipped = np.zeros(n, dtype=bool)
    compute_time = np.zeros(n)
    diverged = False
    watch = _EnvelopeWatch(t, y_ref, y)
    count = 0
    law_code = law_id(law)
    for k, reference in enumerate(reference_series(scenario, t)):
        state = simulator.state
        y[k, :3] = state.position
        y[k, 3:] = quat_to_euler(state.quaternion)
        try:
            vehicle_state = VehicleState(state.position, state.velocity, state.quaternion,
                                         state.body_rates)
            started = time.perf_counter()
            command = controller.update(float(t[k]), vehicle_state, reference)
            compute_time[k] = time.perf_counter() - started
        except ControlInputError:
            if not gimbal:
                y_ref[k, :3] = reference.position  # the reference the failed step was given
            stop = watch.stop(k)   # unless the envelope rule stopped the run before
            diverged, count = True, (k + 1 if stop is None else stop)
            break
        setpoint = command_to_setpoint(command, vehicle, THRUST_LIMITS)
        sample = tick_sample(float(t[k]), law_code, y[k, :3], y[k, 3:], reference, command,
                             setpoint.clipped, compute_time[k])
        y_ref[k], u[k], clipped[k] = sample.y_ref, sample.u, sample.clipped
        try:
            core.step(plant_setpoint(setpoint))
        except PlantInputError:
            stop = watch.stop(k + 1)
            if stop is None:
                raise
            diverged, count = True, stop
            break
        count = k + 1
        if count - watch.checked >= _ENVELOPE_BLOCK:
            stop = watch.stop(count)
            if stop is not None:
                diverged, count = True, stop
                break
    if not diverged:
        stop = watch.stop(count)
        if stop is not None:
            diverged, count = True, stop
    return FlightLog(
        t=t[:count], y=y[:count], y_ref=y_ref[:count], u=u[:count],
        law=np.full(count, law_code), clipped=clipped[:count],
        compute_time=compute_time[:count],
        meta={"scenario": scenario.name, "laws": [law],
              "output": "torque" if gimbal else output, "preset": preset,
              "rate_hz": float(rate_hz), "diverged": diverged, "model": model,
              "physics_dt": physics_dt, "seed": None},
    )


def _plain(value: Any) -> Any:
    """A gains tree (nested frozen dataclasses of arrays) as JSON-ready lists and numbers."""
    if dataclasses.is_dataclass(value):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return value


def scenario_sha256(name_or_path: str) -> str:
    """The SHA-256 of a scenario's TOML file: which version of the scenario a run flew."""
    _load(name_or_path)
    path = Path(name_or_path) if name_or_path.endswith(".toml") else CATALOGUE / f"{name_or_path}.toml"
    return hashlib.sha256(path.read_bytes()).hexdigest()


def law_sha256(law: str) -> str:
    """The SHA-256 of a law's module source: which version of the law a run flew (the shared
    building blocks it imports are not covered; the git commit in ``run.json`` is)."""
    return hashlib.sha256(Path(law_module(law).__file__).read_bytes()).hexdigest()  # type: ignore[arg-type]


def _git_commit() -> str | None:
    """The checkout's commit, read from .git without running git (None outside a checkout)."""
    root = Path(__file__).resolve().parents[2] / ".git"
    try:
        head = (root / "HEAD").read_text().strip()
        if head.startswith("ref: "):
            return (root / head[5:]).read_text().strip()
        return head
    except OSError:
        return None


def run_settings_record(settings: RunSettings, wall_time: float) -> dict[str, Any]:
    """What ``run.json`` holds: the settings, the scenario file's hash, the gains the preset
    gave, the wall-clock cost and the software versions — enough to repeat the run."""
    import platform

    import fcservice

    return {**dataclasses.asdict(settings), "scenario_name": _load(settings.scenario).name,
            "scenario_sha256": scenario_sha256(settings.scenario),
            "law_sha256": law_sha256(settings.law), "git_commit": _git_commit(),
            "wall_time_s": round(wall_time, 3), "deterministic": True,
            "python": platform.python_version(), "numpy": np.__version__,
            "fcservice": getattr(fcservice, "__version__", "0.1.0"),
            "gains": _plain(preset_gains(settings.law, settings.preset,
                                         nominal_vehicle(_vehicle(settings.vehicle))))}


def simulate_settings(settings: RunSettings) -> tuple[FlightLog, dict[str, Any]]:
    """Run `settings`; return the flight and its ``run.json`` record."""
    started = time.perf_counter()
    try:
        log = simulate(settings.scenario, settings.law, settings.preset, settings.output,
                       settings.rate_hz, settings.physics_dt, settings.model, settings.duration,
                       _vehicle(settings.vehicle), settings.attitude_bandwidth)
    except UnknownLawError as exc:
        raise UserError(str(exc)) from None
    return log, run_settings_record(settings, time.perf_counter() - started)


def save_run(run_dir: Path, log: FlightLog, record: dict[str, Any]) -> None:
    """Write the flight and ``run.json`` into `run_dir` (what `fcservice report` reads back)."""
    run_dir.mkdir(parents=True, exist_ok=True)
    save_flight_log(run_dir / FLIGHT_FILE, log)
    (run_dir / RUN_FILE).write_text(json.dumps(record, indent=2))


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", required=True,
                        help="a catalogue name (e.g. iv-eight) or a path to a scenario .toml")
    parser.add_argument("--law", required=True, choices=LAWS)
    parser.add_argument("--preset", default="tuned", choices=PRESETS)
    parser.add_argument("--output", default="torque", choices=OUTPUTS,
                        help="torque: all six thesis laws run (default); attitude: the "
                             "autopilot's inner loop tracks the cascade's attitude")
    parser.add_argument("--rate", type=float, default=250.0, help="control rate [Hz]")
    parser.add_argument("--model", default="newton-euler", choices=MODELS, help="plant model")
    parser.add_argument("--duration", type=float, default=None,
                        help="seconds to fly (default: the scenario's)")
    parser.add_argument("--vehicle", default="thesis",
                        help=f"vehicle flown and told to the laws: {', '.join(vehicle_names())} or a .toml path")
    parser.add_argument("--attitude-bandwidth", type=float, default=None, metavar="RAD_S",
                        help="the plant's attitude-loop bandwidth [rad/s] (attitude output; default ≈ 6.4)")
    parser.add_argument("--out", type=Path, default=None,
                        help="run folder to write (flight, run.json, metrics.json, report, plots)")
    parser.add_argument("--json", action="store_true",
                        help="print the metrics as one JSON object (the keys of metrics.json)")


def run(args: argparse.Namespace) -> int:
    settings = RunSettings(scenario=args.scenario, law=args.law, preset=args.preset,
                           output=args.output, rate_hz=args.rate, model=args.model,
                           duration=args.duration, vehicle=args.vehicle,
                           attitude_bandwidth=args.attitude_bandwidth)
    _check(settings)
    log, record = simulate_settings(settings)
    metrics = compute_metrics(log)
    if args.out is not None:
        save_run(args.out, log, record)
        report = write_report(args.out, log, metrics, record)
        if not args.json:
            print(f"run folder: {args.out} (report: {report})", file=sys.stderr)
    if args.json:
        print(json.dumps(metrics_document(log, metrics), allow_nan=False))
    else:
        print(f"{log.meta['scenario']} / {args.law} ({args.preset}, {log.meta['output']}, "
              f"{args.rate:g} Hz): {record['wall_time_s']:.1f} s wall")
        print(format_metrics(metrics))
    return 0
