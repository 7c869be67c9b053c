"""Any law of this library as a rotorpy controller (``pip install -e '.[rotorpy]'``).

rotorpy (3.x) calls ``controller.update(t, state, flat_output)`` every simulation step and reads
the command for the vehicle's control abstraction. `RotorpyController` wraps a `FlightController`:

- ``cmd_ctbm`` (collective thrust + body moments): the cascade's torque output;
- ``cmd_ctatt`` (collective thrust + attitude quaternion): its attitude output, flown by
  rotorpy's own attitude loop (its ``kp_att``, ``kd_att``).

Frames: rotorpy's world is z-up right-handed (gravity along −z) and its body frame x-forward,
z-up (rotors in its xy-plane, thrust along +z) — the same axes as this library's NWU world and
FLU body, so positions, velocities, rates and moments pass unchanged; only its quaternions are
scalar-last (x, y, z, w), converted by ``plant.frames``. Yaw is measured from world x in both.

`nominal_vehicle` turns a rotorpy ``quad_params`` dict into the `NominalVehicle` the laws
assume: its mass, inertia, k_eta, k_m, rotor speed limits, and as the arm l twice the rotors'
mean |y|, so that l·k_f·Ω² is the vehicle's largest roll moment (X frame: two rotors at
|y| = d/√2 on one side, l = √2 d; + frame: one rotor at d, l = d), and as the linear drag
coefficient the four rotors' drag 4 k_d Ω_hover (what PX4PID feeds forward).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from fcservice.control import Command, FlightController, NominalVehicle, Reference, VehicleState
from fcservice.control.divergence import DivergenceGuard, GuardLimits
from plant.frames import quat_wxyz_to_xyzw, quat_xyzw_to_wxyz

__all__ = [
    "ABSTRACTIONS",
    "CRASH_DISTANCE",
    "Flight",
    "RotorpyController",
    "fly",
    "hover_rotor_speed",
    "nominal_vehicle",
]

#: rotorpy control abstraction → this library's output mode.
ABSTRACTIONS: dict[str, str] = {"cmd_ctbm": "torque", "cmd_ctatt": "attitude"}


def nominal_vehicle(quad_params: dict[str, Any], **overrides: float) -> NominalVehicle:
    """The `NominalVehicle` of a rotorpy ``quad_params`` (e.g.
    ``rotorpy.vehicles.hummingbird_params.quad_params``); `overrides` replace any field."""
    rotors = np.array(list(quad_params["rotor_pos"].values()), dtype=float)
    values: dict[str, float] = {
        "mass": float(quad_params["mass"]),
        "ixx": float(quad_params["Ixx"]),
        "iyy": float(quad_params["Iyy"]),
        "izz": float(quad_params["Izz"]),
        "rotor_inertia": 0.0,  # rotorpy models no rotor gyroscopic torque
        "arm": 2.0 * float(np.mean(np.abs(rotors[:, 1]))),
        "k_f": float(quad_params["k_eta"]),
        "k_m": float(quad_params["k_m"]),
        "rotor_speed_max": float(quad_params["rotor_speed_max"]),
        "rotor_speed_min": float(quad_params["rotor_speed_min"]),
        # rotorpy's rotor drag −k_d Ω v per rotor (in the rotor plane), linearised at hover;
        # its parasitic drag c_D v|v| is ~30× smaller at the circle's 1.26 m/s and left out
        "drag_coefficient": 4.0 * float(quad_params.get("k_d", 0.0)) * hover_rotor_speed(quad_params),
    }
    values.update(overrides)
    return NominalVehicle(**values)


class RotorpyController:
    """A rotorpy controller flying one of this library's laws.

    quad_params: the rotorpy vehicle's parameter dict (its `nominal_vehicle` is what the law
    assumes, unless `vehicle` is given). control_abstraction: ``"cmd_ctbm"`` or ``"cmd_ctatt"``,
    as the rotorpy ``Multirotor`` was made with. rate_hz: the rate rotorpy calls `update` at
    (1 / its t_step). The other keywords go to `FlightController` (law, preset, gains, ...).
    """

    def __init__(
        self,
        quad_params: dict[str, Any],
        control_abstraction: str = "cmd_ctbm",
        *,
        law: str = "nnfobc",
        preset: str = "tuned",
        rate_hz: float = 500.0,
        vehicle: NominalVehicle | None = None,
        **controller_options: Any,
    ) -> None:
        if control_abstraction not in ABSTRACTIONS:
            raise ValueError(
                f"control_abstraction must be one of {', '.join(ABSTRACTIONS)}, got {control_abstraction!r}"
            )
        self.control_abstraction = control_abstraction
        self.vehicle = vehicle if vehicle is not None else nominal_vehicle(quad_params)
        self.controller = FlightController(
            law=law,
            output=ABSTRACTIONS[control_abstraction],
            preset=preset,
            rate_hz=rate_hz,
            vehicle=self.vehicle,
            **controller_options,
        )
        self._last_t: float | None = None
        self._last: dict[str, Any] = {}
        #: The last update's converted state and reference and the library's command (for a guard).
        self.last_state: VehicleState | None = None
        self.last_reference: Reference | None = None
        self.last_command: Command | None = None

    def update(self, t: float, state: dict[str, Any], flat_output: dict[str, Any]) -> dict[str, Any]:
        """rotorpy's controller interface: the command for the state at time t [s].

        rotorpy calls `update` twice at t = 0 (once before its loop); a repeated time returns the
        previous command without stepping the law again."""
        if self._last_t is not None and t <= self._last_t:
            return self._last
        vehicle_state = VehicleState(
            position=state["x"], velocity=state["v"], quaternion=quat_xyzw_to_wxyz(state["q"]), body_rates=state["w"]
        )
        reference = Reference(
            position=flat_output["x"],
            velocity=flat_output["x_dot"],
            acceleration=flat_output["x_ddot"],
            yaw=float(flat_output.get("yaw", 0.0)),
            yaw_rate=float(flat_output.get("yaw_dot", 0.0)),
            yaw_acceleration=float(flat_output.get("yaw_ddot", 0.0)),
        )
        command = self.controller.update(t, vehicle_state, reference)
        self.last_state, self.last_reference, self.last_command = vehicle_state, reference, command
        thrust = float(command.thrust)
        if command.torque is not None:
            self._last = {"cmd_thrust": thrust, "cmd_moment": np.array(command.torque, dtype=float)}
        else:
            assert command.attitude is not None  # attitude output
            self._last = {
                "cmd_thrust": thrust,
                "cmd_q": quat_wxyz_to_xyzw(command.attitude),
                "cmd_w": np.array(command.body_rates, dtype=float),
            }
        self._last_t = float(t)
        return self._last


def hover_rotor_speed(quad_params: dict[str, Any]) -> float:
    """The rotor speed [rad/s] at which the four rotors carry the vehicle's weight (a start
    for rotorpy's ``initial_state['rotor_speeds']``)."""
    return math.sqrt(float(quad_params["mass"]) * 9.81 / (4.0 * float(quad_params["k_eta"])))


@dataclass(frozen=True)
class Flight:
    """What `fly` recorded: t (n,) [s], position and reference (n, 3) [m] after each step;
    crashed: why the flight was stopped early (a non-finite state, or the position error beyond
    `CRASH_DISTANCE`), None if it ran to the end; diverged: the library's divergence guard's
    first verdict on the command (`fcservice.control.divergence`; None for a controller that is
    not a `RotorpyController`, or when it never fired)."""

    t: np.ndarray
    position: np.ndarray
    reference: np.ndarray
    crashed: str | None
    diverged: str | None

    @property
    def rmse(self) -> float:
        """Root-mean-square position error [m] over the flight (nan when it crashed)."""
        if self.crashed is not None:
            return math.nan
        return float(np.sqrt(np.mean(np.sum((self.position - self.reference) ** 2, axis=1))))


#: A position error beyond this [m] ends a flight as a crash (the guard's position limit).
CRASH_DISTANCE = GuardLimits().position_error


def fly(vehicle: Any, controller: Any, trajectory: Any, wind: Any, duration: float, t_step: float) -> Flight:
    """Fly a rotorpy ``Multirotor`` with `controller` (any rotorpy controller) along a rotorpy
    trajectory in a rotorpy wind for `duration` [s], one control update per ``t_step``, the
    way rotorpy's ``simulate`` steps (the wind set on the state, then ``vehicle.step``), without
    its world, sensors and estimator."""
    state = dict(vehicle.initial_state)
    guard = DivergenceGuard() if isinstance(controller, RotorpyController) else None
    steps = round(duration / t_step)
    times, positions, references = np.empty(steps), np.empty((steps, 3)), np.empty((steps, 3))
    crashed = diverged = None
    for k in range(steps):
        t = k * t_step
        state["wind"] = wind.update(t, state["x"])
        flat_output = trajectory.update(t)
        control = controller.update(t, state, flat_output)
        if guard is not None and diverged is None:
            verdict = guard.check(
                controller.controller.config,
                t,
                controller.last_state,
                controller.last_reference,
                controller.last_command,
            )
            diverged = None if verdict is None else f"{verdict.reason} at {t:.2f} s"
        state = vehicle.step(state, control, t_step)
        times[k], positions[k], references[k] = t + t_step, state["x"], trajectory.update(t + t_step)["x"]
        if not all(np.all(np.isfinite(state[key])) for key in ("x", "v", "q", "w")):
            crashed = f"non-finite state at {t:.2f} s"
        elif np.linalg.norm(positions[k] - references[k]) > CRASH_DISTANCE:
            crashed = f"position error > {CRASH_DISTANCE:g} m at {t:.2f} s"
        if crashed is not None:
            return Flight(times[: k + 1], positions[: k + 1], references[: k + 1], crashed, diverged)
    return Flight(times, positions, references, None, diverged)
