"""A small offboard program for the plant's tests: pymavlink codec over plant.link, and a hover controller.

Not a test module: the tests import it. The controller is deliberately simple (PD on
position with gravity feed-forward, PD on attitude in torque mode) and uses only what a
MAVLink client sees, converted through plant.frames.
"""

from __future__ import annotations

import asyncio
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from plant import frames
from plant.autopilot.server import PlantConfig, PlantServer
from plant.link import MavlinkLink, Received
from plant.params import VehicleParams

VEHICLE = VehicleParams()


@dataclass(frozen=True)
class Odometry:
    t: float
    position: np.ndarray  # NWU
    velocity: np.ndarray  # NWU
    quaternion: np.ndarray  # FLU→NWU
    body_rates: np.ndarray  # FLU


def odometry(msg) -> Odometry:
    q_ned = np.asarray(msg.q, dtype=float)
    q = frames.quat_ned_frd_to_nwu_flu(q_ned)
    if msg.child_frame_id == mavlink.MAV_FRAME_LOCAL_NED:   # PX4 (and fcplant --fidelity px4)
        velocity = frames.ned_to_nwu([msg.vx, msg.vy, msg.vz])
    else:                                                   # BODY_FRD
        velocity = frames.quat_to_rotation(q) @ frames.frd_to_flu([msg.vx, msg.vy, msg.vz])
    return Odometry(
        t=msg.time_usec * 1e-6,
        position=frames.ned_to_nwu([msg.x, msg.y, msg.z]),
        velocity=velocity,
        quaternion=q,
        body_rates=frames.frd_to_flu([msg.rollspeed, msg.pitchspeed, msg.yawspeed]),
    )


def hover_attitude(state: Odometry, target: np.ndarray) -> tuple[np.ndarray, float]:
    """Desired attitude (FLU→NWU, the tilt that points thrust along the force) and thrust."""
    acceleration = 4.0 * (target - state.position) - 3.0 * state.velocity
    fx, fy, fz = VEHICLE.mass * (acceleration + np.array([0.0, 0.0, VEHICLE.gravity]))
    norm = math.sqrt(fx * fx + fy * fy + fz * fz)
    zx, zy, zz = fx / norm, fy / norm, fz / norm
    # Shortest arc from the world z axis to the force direction: no yaw.
    half = math.sqrt(2.0 * (1.0 + zz))
    q = np.array([half / 2.0, -zy / half, zx / half, 0.0])
    w, x, y, z = state.quaternion.tolist()
    body_z = (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))  # R[:, 2]
    thrust = (fx * body_z[0] + fy * body_z[1] + fz * body_z[2]) / VEHICLE.thrust_max  # along body z
    return q, min(max(thrust, 0.0), 1.0)


class Client:
    """An offboard program on one link: commands with acks, setpoints, what it heard."""

    def __init__(self, link: MavlinkLink) -> None:
        self.link = link
        self.mav = link.mav
        self.heard: list[Received] = []
        self.statustexts: list[tuple[float, str]] = []  # (last ODOMETRY time, text)
        self.last_odometry: Odometry | None = None
        self._unanswered = False
        self.heartbeat = None

    @classmethod
    async def open(cls, component: int = 191) -> "Client":
        return cls(await MavlinkLink.open("udpin:127.0.0.1:0", system=1, component=component))

    @property
    def url_for_plant(self) -> str:
        return f"udpout:127.0.0.1:{self.link.local_address[1]}?bind=127.0.0.1:0"

    def note(self, rx: Received) -> None:
        self.heard.append(rx)
        kind = rx.msg.get_type()
        if kind == "ODOMETRY":
            self.last_odometry = odometry(rx.msg)
        elif kind == "STATUSTEXT":
            t = self.last_odometry.t if self.last_odometry else 0.0
            self.statustexts.append((t, rx.msg.text))
        elif kind == "HEARTBEAT" and rx.msg.get_srcComponent() == 1:
            self.heartbeat = rx.msg

    def attitude_target(self, q_nwu_flu, thrust: float, type_mask: int = 7, target=(1, 1)):
        """SET_ATTITUDE_TARGET stamped with the state it answers (what a lockstep plant checks)."""
        q = frames.quat_nwu_flu_to_ned_frd(q_nwu_flu)
        return self.mav.set_attitude_target_encode(self._stamp_ms(), *target, type_mask, q.tolist(),
                                                   0.0, 0.0, 0.0, thrust)

    def actuator_target(self, torque_norm_flu, thrust: float, target=(1, 1)):
        controls = [*frames.flu_to_frd(torque_norm_flu).tolist(), thrust, 0.0, 0.0, 0.0, 0.0]
        stamp_us = round(self.last_odometry.t * 1e6) if self.last_odometry else 0
        return self.mav.set_actuator_control_target_encode(stamp_us, 0, *target, controls)

    def _stamp_ms(self) -> int:
        return round(self.last_odometry.t * 1e3) if self.last_odometry else 0

    def command(self, command: int, *params: float) -> None:
        padded = [*map(float, params), *([0.0] * (7 - len(params)))]
        self.link.send(self.mav.command_long_encode(1, 1, command, 0, *padded))

    async def wait_for(self, predicate: Callable[[Received], bool], timeout: float = 5.0) -> Received:
        async with asyncio.timeout(timeout):
            async for rx in self.link.messages():
                self.note(rx)
                if predicate(rx):
                    return rx
        raise AssertionError("link closed")

    async def command_ack(self, command: int, *params: float, timeout: float = 5.0) -> int:
        self.command(command, *params)
        rx = await self.wait_for(lambda rx: rx.msg.get_type() == "COMMAND_ACK" and rx.msg.command == command,
                                 timeout)
        return rx.msg.result

    async def fly(self, setpoint_of: Callable[[Odometry], object], until: Callable[[Odometry], bool],
                  on_state: Callable[[Odometry], None] = lambda s: None, timeout: float = 30.0) -> Odometry:
        """Answer every ODOMETRY with one setpoint (lockstep) until ``until(state)``.

        A state left unanswered by the previous call (or a command in between) is answered
        first: a lockstep plant waits for that setpoint to advance, so the run stays
        deterministic instead of falling back to real time.
        """
        if self.last_odometry is not None and self._unanswered:
            self.link.send(setpoint_of(self.last_odometry))
        async with asyncio.timeout(timeout):
            async for rx in self.link.messages():
                self.note(rx)
                if rx.msg.get_type() != "ODOMETRY":
                    continue
                state = self.last_odometry
                on_state(state)
                if until(state):
                    self._unanswered = True
                    return state
                self.link.send(setpoint_of(state))
        raise AssertionError("link closed")

    async def close(self) -> None:
        await self.link.close()


async def start_plant(client: Client, **overrides) -> PlantServer:
    """A lockstep plant for ``client``; the ``ideal`` fidelity unless told (these tests judge the
    plant's own loops and rules on the exact state; PX4's are in test_px4_fidelity.py)."""
    overrides.setdefault("fidelity", "ideal")
    config = PlantConfig(api=client.url_for_plant, gcs=None, lockstep=True, **overrides)
    plant = PlantServer(config)
    await plant.__aenter__()
    # The client listens (udpin): it learns where the plant is from the plant's first frame.
    await client.wait_for(lambda rx: rx.msg.get_type() == "HEARTBEAT")
    return plant


def is_offboard(heartbeat) -> bool:
    return heartbeat is not None and (heartbeat.custom_mode >> 16) & 0xFF == 6


def attitude_hover(target):
    target = np.asarray(target, dtype=float)

    def setpoint(client: Client, state: Odometry):
        q, thrust = hover_attitude(state, target)
        return client.attitude_target(q, thrust)

    return setpoint


def torque_hover(target):
    """Torque mode: the same position loop, then a PD attitude loop written here."""
    target = np.asarray(target, dtype=float)

    def setpoint(client: Client, state: Odometry):
        q_d, thrust = hover_attitude(state, target)
        q_error = frames.quat_multiply(frames.quat_conjugate(state.quaternion), q_d)
        error = 2.0 * np.sign(q_error[0] or 1.0) * q_error[1:]
        acceleration = np.array([120.0, 120.0, 40.0]) * error - np.array([20.0, 20.0, 10.0]) * state.body_rates
        torque = VEHICLE.inertia * acceleration
        return client.actuator_target(np.clip(torque / VEHICLE.torque_max, -1.0, 1.0), thrust)

    return setpoint



async def take_off(client: Client, setpoint_of, climb_until: float) -> None:
    """Stream setpoints, arm, enter OFFBOARD, then fly ``setpoint_of`` until ``climb_until`` [s]."""
    await client.fly(lambda s: setpoint_of(client, s), until=lambda s: s.t >= 0.3)
    assert await client.command_ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
    assert await client.command_ack(mavlink.MAV_CMD_DO_SET_MODE, 1, 6) == mavlink.MAV_RESULT_ACCEPTED
    await client.fly(lambda s: setpoint_of(client, s), until=lambda s: s.t >= climb_until)
