"""In-process closed loop for the controller tests: a FlightController flying plant.Simulator
through the emulated autopilot (``plant.autopilot.core.AutopilotCore``), as the service does.

Torque output: normalised torques and thrust go through the plant's mixer. Attitude output: the
plant's PX4-like attitude and rate loops track the attitude target.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Callable

import numpy as np

from fcservice.control.cascade import CascadeState, FlightController, cascade_step, initial_cascade_state
from fcservice.control.subsystems import SubsystemInputs, nominal_model
from fcservice.control.types import Command, Reference, VehicleState
from fcservice.control.vehicle import NominalVehicle
from plant.autopilot.core import AutopilotCore
from plant.autopilot.setpoints import AttitudeSetpoint, TorqueSetpoint
from plant.frames import euler_rates_to_body_rates, euler_to_quat, quat_to_euler
from plant.params import VehicleParams
from plant.scenario import InitialState
from plant.simulator import Simulator

HOVER = InitialState(position=(0.0, 0.0, 2.0))


@dataclass(frozen=True)
class FlightLog:
    """Per control tick: t (k,), position (k, 3), euler (k, 3), reference position (k, 3),
    reference attitude (k, 3), thrust (k,), torque (k, 3) or attitude (k, 4), u (k, 6),
    adaptive norm (k, 6), saturated (k,) rotor saturation during the tick, measured (k, 13) the
    state the controller saw: position, velocity, quaternion, body rates."""

    t: np.ndarray
    position: np.ndarray
    euler: np.ndarray
    reference: np.ndarray
    attitude_reference: np.ndarray
    thrust: np.ndarray
    torque: np.ndarray
    attitude: np.ndarray
    u: np.ndarray
    adaptive_norm: np.ndarray
    saturated: np.ndarray
    measured: np.ndarray

    @property
    def finite(self) -> bool:
        return bool(np.all(np.isfinite(self.position)) and np.all(np.isfinite(self.euler)))

    def position_error(self) -> np.ndarray:
        return np.linalg.norm(self.reference - self.position, axis=-1)

    def rmse(self, t_from: float = 0.0) -> float:
        keep = self.t >= t_from
        return float(np.sqrt(np.mean(self.position_error()[keep] ** 2)))


def hold(position: tuple[float, float, float] = (0.0, 0.0, 2.0), yaw: float = 0.0) -> Callable[[float], Reference]:
    return lambda t: Reference(position=position, yaw=yaw)


def step_reference(t_step: float = 1.0, size: float = 1.0) -> Callable[[float], Reference]:
    """A 1 m step in x (and y) at t_step, from hover at 2 m."""
    return lambda t: Reference(position=(size if t >= t_step else 0.0, 0.0, 2.0))


def circle(radius: float = 1.0, period: float = 20.0, z: float = 2.0) -> Callable[[float], Reference]:
    """A slow horizontal circle starting at the hover point (x = r(cos ωt − 1), y = r sin ωt)."""
    w = 2 * np.pi / period

    def reference(t: float) -> Reference:
        c, s = np.cos(w * t), np.sin(w * t)
        return Reference(
            position=(radius * (c - 1.0), radius * s, z),
            velocity=(-radius * w * s, radius * w * c, 0.0),
            acceleration=(-radius * w * w * c, -radius * w * w * s, 0.0),
        )

    return reference


def setpoint(cmd: Command, params: VehicleParams) -> AttitudeSetpoint | TorqueSetpoint:
    """The autopilot setpoint of a command (thrust and torques normalised by the maxima)."""
    thrust_norm = float(np.clip(cmd.thrust / params.thrust_max, 0.0, 1.0))
    if cmd.torque is not None:
        torque_norm = np.clip(cmd.torque / params.torque_max, -1.0, 1.0)
        return TorqueSetpoint(tuple(torque_norm.tolist()), thrust_norm)
    return AttitudeSetpoint(tuple(cmd.attitude.tolist()), thrust_norm, tuple(cmd.body_rates.tolist()))


def fly(
    fc: FlightController,
    reference: Callable[[float], Reference],
    duration: float,
    *,
    params: VehicleParams = VehicleParams(),
    initial: InitialState = HOVER,
    rate_hz: float = 250.0,
    noise_std: float = 0.0,
    rng: np.random.Generator | None = None,
    on_tick: Callable[[int, float, FlightController], None] | None = None,
    rig: str = "free",
    period: Callable[[int], float] | None = None,
) -> FlightLog:
    """Fly ``duration`` seconds; stops early (and returns what it has) once the state is not
    finite or the vehicle is 50 m off. ``noise_std`` adds white noise to the measured state.
    The controller gets a state every 1/rate_hz, or every ``period(k)`` seconds (k-th tick; a
    multiple of the 1 ms physics step), stamped with the vehicle's time."""
    sim = Simulator(params, rig=rig)
    sim.reset(initial)
    core = AutopilotCore(sim, control_period=1.0 / rate_hz)
    core.set_armed(True)
    control_steps = int(round(duration * rate_hz))
    rows: dict[str, list] = {k: [] for k in FlightLog.__dataclass_fields__}
    t = 0.0
    for k in range(control_steps if period is None else 10**9):
        if period is None:
            t = k / rate_hz
        elif t >= duration:
            break
        s = sim.state
        measured = [s.position, s.velocity, s.quaternion, s.body_rates]
        if noise_std > 0.0:
            assert rng is not None
            measured = [m + noise_std * rng.standard_normal(m.shape) for m in measured]
            measured[2] = measured[2] / np.linalg.norm(measured[2])
        if on_tick is not None:
            on_tick(k, t, fc)
        ref = reference(t)
        cmd: Command = fc.update(t, VehicleState(*measured), ref)
        saturated_before = sim.saturation.saturated_steps
        if period is not None:
            core.control_period = period(k)
        core.step(setpoint(cmd, params))
        saturated = sim.saturation.saturated_steps > saturated_before
        rows["t"].append(t)
        rows["position"].append(s.position)
        rows["euler"].append(quat_to_euler(s.quaternion))
        rows["reference"].append(ref.position if ref.position is not None else np.zeros(3))
        rows["attitude_reference"].append(cmd.attitude_reference)
        rows["thrust"].append(cmd.thrust)
        rows["torque"].append(cmd.torque if cmd.torque is not None else np.zeros(3))
        rows["attitude"].append(cmd.attitude if cmd.attitude is not None else np.zeros(4))
        rows["u"].append(cmd.u)
        rows["adaptive_norm"].append(cmd.diagnostics.adaptive_norm)
        rows["saturated"].append(saturated)
        rows["measured"].append(np.concatenate(measured))
        if not np.all(np.isfinite(sim.state.position)) or np.linalg.norm(sim.state.position) > 50.0:
            break
        if period is not None:
            t += core.control_period
    return FlightLog(**{k: np.asarray(v) for k, v in rows.items()})


@dataclass(frozen=True)
class SubsystemLog:
    """Per step of `fly_subsystems`: t (k,), x1, x2, yd, u, adaptive_norm (k, ..., 6)."""

    t: np.ndarray
    x1: np.ndarray
    x2: np.ndarray
    yd: np.ndarray
    yd_dot: np.ndarray
    u: np.ndarray
    adaptive_norm: np.ndarray


def sinusoid_reference(amplitude: np.ndarray, omega: np.ndarray) -> Callable[[float], tuple[np.ndarray, ...]]:
    """y_d = a sin(ωt) per subsystem, with analytic derivatives."""
    a, w = np.asarray(amplitude, dtype=float), np.asarray(omega, dtype=float)
    return lambda t: (a * np.sin(w * t), a * w * np.cos(w * t), -a * w * w * np.sin(w * t))


def fly_subsystems(
    law: object,
    gains: object,
    x1: np.ndarray,
    x2: np.ndarray,
    reference: Callable[[float], tuple[np.ndarray, ...]],
    duration: float,
    dt: float,
    *,
    true_model: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None,
    disturbance: Callable[[float, np.ndarray], np.ndarray] | None = None,
    previous_u: np.ndarray | None = None,
    noise_std: float = 0.0,
    rng: np.random.Generator | None = None,
    on_step: Callable[[object, SubsystemInputs, object], None] | None = None,
) -> SubsystemLog:
    """The six SISO subsystems x1' = x2, x2' = F + G U (+ disturbance) of II.25–II.27 under a law.

    The law sees the nominal model; the plant integrates ``true_model`` (default: the nominal
    one) by semi-implicit Euler with step dt, the law running every step. x1, x2 (..., 6).
    ``noise_std`` adds white noise to what the law measures; ``on_step(gains, inputs, state)``
    sees each new law state.
    """
    vehicle = NominalVehicle()
    nominal = lambda a, b: nominal_model(vehicle, a, b)  # noqa: E731
    true_model = true_model or nominal
    x1, x2 = np.array(x1, dtype=float), np.array(x2, dtype=float)
    steps = int(round(duration / dt))
    rows: dict[str, list] = {k: [] for k in SubsystemLog.__dataclass_fields__}
    state = None
    for k in range(steps):
        t = k * dt
        yd, yd_dot, yd_ddot = (np.broadcast_to(v, x1.shape) for v in reference(t))
        m1, m2 = x1, x2
        if noise_std > 0.0:
            assert rng is not None
            m1 = x1 + noise_std * rng.standard_normal(x1.shape)
            m2 = x2 + noise_std * rng.standard_normal(x2.shape)
        f, g = nominal(m1, m2)
        inputs = SubsystemInputs(m1, m2, yd, yd_dot, yd_ddot, f, g)
        if state is None:
            start_u = np.zeros(x1.shape) if previous_u is None else previous_u
            state = law.initial_state(gains, inputs, start_u)
        state, u, diagnostics = law.step(gains, state, inputs, dt)
        if on_step is not None:
            on_step(gains, inputs, state)
        for name, value in (("t", t), ("x1", x1), ("x2", x2), ("yd", yd), ("yd_dot", yd_dot), ("u", u),
                            ("adaptive_norm", diagnostics.adaptive_norm)):
            rows[name].append(np.copy(value))
        f_true, g_true = true_model(x1, x2)
        acceleration = f_true + g_true * u
        if disturbance is not None:
            acceleration = acceleration + disturbance(t, x1)
        x2 = x2 + dt * acceleration
        x1 = x1 + dt * x2
    return SubsystemLog(**{k: np.asarray(v) for k, v in rows.items()})


def mission(t_step: float = 0.5, t_circle: float = 4.5, radius: float = 0.5, period: float = 8.0) -> Callable[[float], Reference]:
    """Hover at (0, 0, 2) m, a 1 m step north at t_step, then from t_circle a slow circle of
    ``radius`` through the new point (centripetal acceleration r ω² ≈ 0.3 m/s² by default)."""
    w = 2 * np.pi / period

    def reference(t: float) -> Reference:
        if t < t_circle:
            return Reference(position=(1.0 if t >= t_step else 0.0, 0.0, 2.0))
        c, s = np.cos(w * (t - t_circle)), np.sin(w * (t - t_circle))
        return Reference(
            position=(1.0 + radius * (c - 1.0), radius * s, 2.0),
            velocity=(-radius * w * s, radius * w * c, 0.0),
            acceleration=(-radius * w * w * c, -radius * w * w * s, 0.0),
        )

    return reference


#: Law-state fields that are constants of a run (no dynamics of their own): the Caputo origin,
#: the networks' prior weights and the fractional operators' filter. Left out of the
#: linearisation, they would only add eigenvalues at exactly 1.
_CONSTANT_FIELDS = {"origin", "pi_f0", "pi_g0", "operator"}


def _leaves(obj: object, path: tuple[str, ...] = ()) -> list[tuple[tuple[str, ...], np.ndarray]]:
    if dataclasses.is_dataclass(obj):
        out = []
        for f in dataclasses.fields(obj):
            if f.init and f.name not in _CONSTANT_FIELDS:
                out += _leaves(getattr(obj, f.name), path + (f.name,))
        return out
    if isinstance(obj, np.ndarray) and obj.dtype.kind == "f":
        return [(path, obj)]
    return []


def _with_leaves(obj: object, values: dict[tuple[str, ...], np.ndarray], path: tuple[str, ...] = ()) -> object:
    if dataclasses.is_dataclass(obj):
        changes = {
            f.name: _with_leaves(getattr(obj, f.name), values, path + (f.name,))
            for f in dataclasses.fields(obj)
            if f.init and f.name not in _CONSTANT_FIELDS
        }
        return dataclasses.replace(obj, **changes)
    return values.get(path, obj)


def closed_loop_jacobian(law: str, preset: str, rate_hz: float = 250.0) -> np.ndarray:
    """The Jacobian of the sampled closed loop (torque output) at hover: plant (the thesis
    model, 12 states, held U over the control period) + the cascade's dynamic state (the
    law's states and the command filter), one control period per application, by central
    differences. Its spectral radius > 1 means the preset is unstable at ``rate_hz``."""
    params = VehicleParams()
    config = FlightController(law=law, output="torque", preset=preset, rate_hz=rate_hz).config
    reference = Reference(position=(0.0, 0.0, 2.0))
    plant0 = np.array([0.0, 0.0, 2.0] + [0.0] * 9)
    sim = Simulator(params, model="thesis")
    sim.armed = True
    physics_steps = int(round(1.0 / (rate_hz * sim.dt)))

    def close(z_plant: np.ndarray, controller: CascadeState) -> tuple[np.ndarray, CascadeState]:
        p, v, euler, rates = z_plant[0:3], z_plant[3:6], z_plant[6:9], z_plant[9:12]
        state = VehicleState(p, v, euler_to_quat(euler), euler_rates_to_body_rates(euler, rates))
        # every application is the same control period, at t = 1 s after a state one period before
        controller = dataclasses.replace(controller, t=1.0 - 1.0 / rate_hz)
        controller, cmd = cascade_step(config, controller, 1.0, state, reference)
        sim.reset(InitialState(tuple(p), tuple(v), tuple(euler), tuple(rates)), rotor_speeds=np.full(4, params.hover_rotor_speed))
        sim.armed = True
        u4 = [cmd.thrust, cmd.torque[0] / params.arm_length, cmd.torque[1] / params.arm_length, cmd.torque[2]]
        for _ in range(physics_steps):
            sim.step_forces(u4)
        s = sim.state
        euler_next = quat_to_euler(s.quaternion)
        # the thesis model reports its Euler rates as body rates
        return np.concatenate((s.position, s.velocity, euler_next, s.body_rates)), controller

    # one step at the equilibrium creates every lazily started state (e.g. FOBC's operators)
    _, controller0 = close(plant0, initial_cascade_state())
    parts = [("position_law",), ("attitude_law",), ("attitude_filter",)]
    leaves = [(part + path, leaf) for part in parts for path, leaf in _leaves(getattr(controller0, part[0]))]
    z0 = np.concatenate([plant0] + [leaf.ravel() for _, leaf in leaves])

    def unflatten(z: np.ndarray) -> tuple[np.ndarray, CascadeState]:
        values, offset = {}, 12
        for path, leaf in leaves:
            values[path] = z[offset:offset + leaf.size].reshape(leaf.shape)
            offset += leaf.size
        changes = {}
        for part in parts:
            sub = {path[1:]: value for path, value in values.items() if path[0] == part[0]}
            changes[part[0]] = _with_leaves(getattr(controller0, part[0]), sub)
        return z[:12], dataclasses.replace(controller0, **changes)

    def flatten(z_plant: np.ndarray, controller: CascadeState) -> np.ndarray:
        out = [z_plant]
        for part in parts:
            out += [leaf.ravel() for _, leaf in _leaves(getattr(controller, part[0]))]
        return np.concatenate(out)

    step = lambda z: flatten(*close(*unflatten(z)))  # noqa: E731
    jacobian = np.empty((z0.size, z0.size))
    for i in range(z0.size):
        h = 1e-6 * max(1.0, abs(z0[i]))
        dz = np.zeros_like(z0)
        dz[i] = h
        jacobian[:, i] = (step(z0 + dz) - step(z0 - dz)) / (2 * h)
    return jacobian


def spectral_radius(jacobian: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(jacobian))))


#: Mass +30 %, inertia +50 %: the plant on which an adaptive law must keep its tracking.
HEAVY = VehicleParams().scaled(mass=1.3, ixx=1.5, iyy=1.5, izz=1.5)


def heavy_mission_rmse(law: str) -> float:
    """Position RMSE after 1 s of a 4 s step-and-circle `mission` on HEAVY, torque output."""
    log = fly(FlightController(law=law, output="torque"), mission(0.25, 2.5), 4.0, params=HEAVY)
    assert log.finite
    return log.rmse(1.0)
