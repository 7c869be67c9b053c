"""Fuzzing the plant's MAVLink intake, in process: hostile datagrams into the links' receive path.

Not a test module (the tests import it); also a script for the long run::

    python tests/support/plant_fuzz.py --inputs 10000000 --seed 1 [--signing]

Each input is one datagram, handed to ``MavlinkLink._on_bytes`` exactly as the socket would, while
the plant's own tasks (the receivers and the clock of :meth:`PlantServer.serve`) run: an
exception escaping a handler ends ``serve`` and the run. Inputs, drawn from a seeded
``numpy.random.Generator``:

- random bytes, half of them starting with a MAVLink magic byte;
- valid frames (right length and CRC) of any message of the dialect with hostile field values:
  NaN, ±Inf, ±float32 max, extreme and negative integers, non-UTF-8 strings, aimed at the
  autopilot (target 1/1, the commands and parameter names it knows) most of the time;
- frames with unknown message ids, MAVLink 1 frames;
- valid frames truncated, bit-flipped, with bytes inserted or removed, the signed flag set;
- several frames in one datagram, and replays of earlier frames;
- from 40 source addresses, more than a link keeps peers for.

After each batch the invariants are checked: the vehicle's state and the setpoint the physics
flies are finite, the links' per-peer state and queues are bounded.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import os
import socket
import sys
import time
from dataclasses import dataclass
from typing import Iterator

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from plant.autopilot import params as plant_params
from plant.autopilot.core import AutopilotCore
from plant.autopilot.server import PlantConfig, PlantServer
from plant.autopilot.setpoints import AttitudeSetpoint, PositionSetpoint, TorqueSetpoint

HOSTILE_FLOATS = (math.nan, -math.nan, math.inf, -math.inf, 3.4e38, -3.4e38, 1e-45, -0.0, 0.0, 1.0, -1.0,
                  0.5, 1.0001, 1e9, -1e9)
PLANT_MESSAGES = tuple(mavlink.mavlink_map[i] for i in (
    mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET, mavlink.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET,
    mavlink.MAVLINK_MSG_ID_COMMAND_LONG, mavlink.MAVLINK_MSG_ID_COMMAND_INT, mavlink.MAVLINK_MSG_ID_SET_MODE,
    mavlink.MAVLINK_MSG_ID_TIMESYNC, mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ, mavlink.MAVLINK_MSG_ID_PARAM_SET,
    mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST, mavlink.MAVLINK_MSG_ID_HEARTBEAT))
SERVICE_MESSAGES = tuple(mavlink.mavlink_map[i] for i in (
    mavlink.MAVLINK_MSG_ID_ODOMETRY, mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_COMMAND_ACK,
    mavlink.MAVLINK_MSG_ID_PARAM_SET, mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ,
    mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST, mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
    mavlink.MAVLINK_MSG_ID_STATUSTEXT, mavlink.MAVLINK_MSG_ID_COMMAND_LONG, mavlink.MAVLINK_MSG_ID_TIMESYNC,
    mavlink.MAVLINK_MSG_ID_PARAM_VALUE, mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE))
ALL_MESSAGES = tuple(mavlink.mavlink_map[i] for i in sorted(mavlink.mavlink_map))
COMMANDS = (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
            mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_CMD_NAV_LAND,
            mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, mavlink.MAV_CMD_USER_1)
PARAM_NAMES = tuple(spec.name.encode() for spec in plant_params.PARAMETERS)
# Parameters that make each physics step slow or rebuild the vehicle are left to their own tests:
# a fuzz run that sets SIM_DT = 1e-4 measures the machine, not the intake.
SLOW_PARAMS = (b"SIM_DT",)
_INT_RANGES = {"uint8_t": (0, 255), "int8_t": (-128, 127), "uint16_t": (0, 65535), "int16_t": (-32768, 32767),
               "uint32_t": (0, 2**32 - 1), "int32_t": (-2**31, 2**31 - 1), "uint64_t": (0, 2**64 - 1),
               "int64_t": (-2**63, 2**63 - 1)}
SOURCES = tuple(("127.0.0.1", 40000 + k) for k in range(40))
BATCH = 200  # inputs between invariant checks (below the link queue's 1000, so nothing is dropped)


@dataclass(frozen=True)
class FuzzReport:
    """What a run did and what the plant counted."""

    inputs: int
    seconds: float
    physics_steps: int
    frames_decoded: int
    bad_bytes: int
    accepted_setpoints: int
    rejected_setpoints: int
    forwarded: int
    signing_refused: int
    max_parsers: int
    max_queue: int
    rss_growth_mb: float  # resident memory at the end minus after the first tenth of the run

    @property
    def inputs_per_second(self) -> float:
        return self.inputs / self.seconds


def _field_value(rng: np.random.Generator, name: str, kind: str) -> object:
    if kind in ("float", "double"):
        if rng.random() < 0.5:
            return HOSTILE_FLOATS[rng.integers(len(HOSTILE_FLOATS))]
        return float(rng.normal(0.0, 10.0 ** rng.integers(-3, 6)))
    low, high = _INT_RANGES[kind]
    if name == "target_system" and rng.random() < 0.8:
        return 1
    if name == "target_component" and rng.random() < 0.8:
        return int(rng.choice((0, 1, 191)))
    if name == "command" and rng.random() < 0.8:
        return int(COMMANDS[rng.integers(len(COMMANDS))])
    pick = rng.random()
    if pick < 0.3:
        return (low, high, 0, 1, -1 if low < 0 else high - 1)[rng.integers(5)]
    return int(rng.integers(low, high, endpoint=True, dtype=np.uint64 if high > 2**63 else np.int64))


def _char_value(rng: np.random.Generator, name: str, length: int) -> bytes:
    if name == "param_id" and rng.random() < 0.5:
        while (choice := PARAM_NAMES[rng.integers(len(PARAM_NAMES))]) in SLOW_PARAMS:
            pass
        return choice
    data = rng.integers(0, 256, rng.integers(0, length + 1), dtype=np.uint8).tobytes()
    return data.replace(b"\x00", b"\xff")  # non-UTF-8, no early terminator


def hostile_message(rng: np.random.Generator, cls: type) -> mavlink.MAVLink_message:
    """A message of type ``cls`` with every field drawn from the hostile pools."""
    values = []
    # array_lengths is in wire order; orders[i] is where field i sits on the wire.
    for name, kind, wire in zip(cls.fieldnames, cls.fieldtypes, cls.orders):
        length = cls.array_lengths[wire]
        if kind == "char":
            values.append(_char_value(rng, name, max(length, 1)))
        elif length:
            values.append([_field_value(rng, name, kind) for _ in range(length)])
        else:
            values.append(_field_value(rng, name, kind))
    if cls is mavlink.MAVLink_param_set_message and bytes(values[2]).rstrip(b"\x00") in SLOW_PARAMS:
        values[2] = b"NO_SUCH_PARAM"
    return cls(*values)


def unknown_frame(rng: np.random.Generator) -> bytes:
    """A MAVLink 2 frame with a message id the dialect does not define (its CRC cannot be checked)."""
    while (message_id := int(rng.integers(0, 2**24))) in mavlink.mavlink_map:
        pass
    payload = rng.integers(0, 256, rng.integers(0, 60), dtype=np.uint8).tobytes()
    header = bytes((mavlink.PROTOCOL_MARKER_V2, len(payload), 0, 0, 0, 255, 190)) + message_id.to_bytes(3, "little")
    return header + payload + rng.integers(0, 256, 2, dtype=np.uint8).tobytes()


def mutate(rng: np.random.Generator, frame: bytes) -> bytes:
    """One damaged copy of a valid frame."""
    data = bytearray(frame)
    how = rng.integers(6)
    if how == 0 and len(data) > 1:
        return bytes(data[: rng.integers(1, len(data))])  # truncated
    if how == 1:
        for _ in range(rng.integers(1, 4)):
            data[rng.integers(len(data))] ^= 1 << int(rng.integers(8))
    elif how == 2:
        data.insert(int(rng.integers(len(data) + 1)), int(rng.integers(256)))
    elif how == 3 and len(data) > 1:
        del data[rng.integers(len(data))]
    elif how == 4:
        data[1] = int(rng.integers(256))  # a length that lies
    else:
        data[2] |= mavlink.MAVLINK_IFLAG_SIGNED  # claims a signature it does not have
    return bytes(data)


def fresh_frame(rng: np.random.Generator, codec: mavlink.MAVLink, aimed: tuple[type, ...] = PLANT_MESSAGES,
                spoof_vehicle: bool = True) -> bytes:
    """A valid frame of a random message (of the ``aimed`` ones, mostly) with hostile field values.

    With ``spoof_vehicle`` False no frame claims to come from system 1 (the vehicle and the service).
    """
    classes = aimed if rng.random() < 0.7 else ALL_MESSAGES
    cls = classes[rng.integers(len(classes))]
    codec.srcSystem = int(rng.choice((255, 1, 0, int(rng.integers(256)))))
    if not spoof_vehicle and codec.srcSystem == 1:
        codec.srcSystem = int(rng.integers(2, 256))
    codec.srcComponent = int(rng.choice((190, 191, 1, int(rng.integers(256)))))
    codec.seq = int(rng.integers(256))
    v1 = rng.random() < 0.05 and cls.id < 256
    return hostile_message(rng, cls).pack(codec, force_mavlink1=v1)


def fuzz_inputs(rng: np.random.Generator, codec: mavlink.MAVLink, corpus_size: int = 1024,
                aimed: tuple[type, ...] = PLANT_MESSAGES, spoof_vehicle: bool = True) -> Iterator[bytes]:
    """An endless stream of hostile datagrams (see the module docstring).

    Building a frame costs more than the plant takes to refuse it, so valid frames come from a
    corpus that one input in ten renews; the rest are the corpus's frames replayed, damaged or
    strung together, random bytes and unknown ids.
    """
    corpus = [fresh_frame(rng, codec, aimed, spoof_vehicle) for _ in range(corpus_size)]
    while True:
        kind = rng.random()
        if kind < 0.15:
            data = rng.integers(0, 256, rng.integers(0, 300), dtype=np.uint8).tobytes()
            if data and kind < 0.075:
                data = bytes((mavlink.PROTOCOL_MARKER_V2 if kind < 0.04 else mavlink.PROTOCOL_MARKER_V1,)) + data[1:]
            yield data
        elif kind < 0.2:
            yield unknown_frame(rng)
        elif kind < 0.3:
            frame = fresh_frame(rng, codec, aimed, spoof_vehicle)
            corpus[rng.integers(corpus_size)] = frame
            yield frame
        elif kind < 0.6:
            yield corpus[rng.integers(corpus_size)]  # valid, and a replay
        elif kind < 0.9:
            yield mutate(rng, corpus[rng.integers(corpus_size)])
        else:
            yield b"".join(corpus[i] for i in rng.integers(corpus_size, size=rng.integers(2, 5)))


class _CountingSocket:
    """Wraps a link's UDP socket in the in-process fuzz: counts what would go out, sends nothing.

    Replies to the fuzz's made-up peers would only cost syscalls; the real-UDP test covers sockets.
    """

    def __init__(self, real: socket.socket) -> None:
        self._real = real
        self.sent = 0

    def sendto(self, data: bytes, addr: object = None) -> None:
        self.sent += 1

    def __getattr__(self, name: str) -> object:
        return getattr(self._real, name)


def _rss_mb() -> float:
    with open(f"/proc/{os.getpid()}/statm") as statm:
        return int(statm.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def _finite_setpoint(setpoint: object) -> bool:
    if setpoint is None:
        return True
    if isinstance(setpoint, AttitudeSetpoint):
        values = (*setpoint.q_nwu_flu, setpoint.thrust_norm, *setpoint.body_rates_ff)
    elif isinstance(setpoint, TorqueSetpoint):
        values = (*setpoint.torque_norm, setpoint.thrust_norm)
    elif isinstance(setpoint, PositionSetpoint):
        values = (*setpoint.position_nwu, setpoint.yaw, setpoint.vertical_speed or 0.0)
    else:
        return False
    return all(math.isfinite(v) for v in values)


def check_invariants(plant: PlantServer) -> None:
    """Raise AssertionError when the fuzz got somewhere it must not."""
    core: AutopilotCore = plant.core
    state = core.state
    for name in ("position", "velocity", "quaternion", "body_rates", "rotor_speeds"):
        assert np.all(np.isfinite(getattr(state, name))), f"non-finite {name}: {getattr(state, name)}"
    assert math.isfinite(state.t)
    assert _finite_setpoint(plant.vehicle.offboard_setpoint) and _finite_setpoint(plant.vehicle.hold_target), "non-finite setpoint"
    assert all(math.isfinite(v) for v in plant.values.values()), "non-finite parameter"
    assert plant.stats.internal_errors == 0, "a frame made a plant handler raise"
    for channel in plant.channels:
        link = channel.link
        assert len(link._parsers) <= 16 + 1 and len(link._peers) <= 16 and len(link._buckets) <= 256
        assert all(parser.buf_len() < 300 for parser in link._parsers.values())
        assert len(link._signing.stream_timestamps) <= 1024


async def fuzz_plant(inputs: int, seed: int, signing_key: bytes | None = None,
                     progress: bool = False) -> FuzzReport:
    """Feed ``inputs`` hostile datagrams to a lockstep plant's API and GCS links; check after each batch.

    With ``signing_key`` the plant signs and the fuzz does not: nothing but HEARTBEAT may be
    obeyed, so the run also asserts that no setpoint was accepted and the vehicle never armed.
    """
    rng = np.random.default_rng(seed)
    config = PlantConfig(api="udpin:127.0.0.1:0", gcs="udpin:127.0.0.1:0", lockstep=True,
                         signing_key=signing_key, api_rx_limit_hz=None, gcs_rx_limit_hz=None)
    plant = PlantServer(config)
    physics_steps = 0

    def checked_step(core: AutopilotCore, setpoint: object) -> object:
        nonlocal physics_steps
        assert _finite_setpoint(setpoint), f"a non-finite setpoint reached the physics: {setpoint}"
        physics_steps += 1
        return unchecked_step(core, setpoint)

    # Every setpoint the physics flies goes through AutopilotCore.step, whichever core is current.
    unchecked_step = AutopilotCore.step
    AutopilotCore.step = checked_step  # type: ignore[method-assign]
    await plant.open()
    for channel in plant.channels:
        channel.link._udp = _CountingSocket(channel.link._udp)
    serving = asyncio.get_running_loop().create_task(plant.serve())
    codec = mavlink.MAVLink(None)
    stream = fuzz_inputs(rng, codec)
    started = time.perf_counter()
    max_queue = 0
    rss_warm: float | None = None
    done = 0
    try:
        while done < inputs:
            count = min(BATCH, inputs - done)
            for _ in range(count):
                channel = plant.channels[0] if rng.random() < 0.8 else plant.channels[1]
                channel.link._on_bytes(next(stream), SOURCES[rng.integers(len(SOURCES))], whole_frames=True)
            done += count
            max_queue = max(max_queue, *(c.link._queue.qsize() for c in plant.channels))
            while any(c.link._queue.qsize() for c in plant.channels) and not serving.done():
                await asyncio.sleep(0)
            if serving.done():
                serving.result()  # an exception escaped a plant task: raise it here
                raise AssertionError("the plant stopped serving")
            check_invariants(plant)
            if signing_key is not None:
                assert plant.stats.accepted_setpoints == 0 and not plant.modes.armed, "obeyed an unsigned frame"
            if rss_warm is None and done >= inputs // 10:
                rss_warm = _rss_mb()  # after warm-up: allocator pools, the replay history, caches
            if progress and done % 100_000 == 0:
                rate = done / (time.perf_counter() - started)
                print(f"{done} inputs, {rate:.0f}/s, rss {_rss_mb():.1f} MB", file=sys.stderr, flush=True)
        seconds = time.perf_counter() - started
    finally:
        AutopilotCore.step = unchecked_step  # type: ignore[method-assign]
        serving.cancel()
        try:
            await serving
        except asyncio.CancelledError:
            pass
    stats = [c.link.stats for c in plant.channels]
    return FuzzReport(
        inputs=inputs, seconds=seconds, physics_steps=physics_steps,
        frames_decoded=sum(s.rx_messages for s in stats),
        bad_bytes=sum(s.rx_bad_bytes for s in stats),
        accepted_setpoints=plant.stats.accepted_setpoints,
        rejected_setpoints=plant.stats.rejected_setpoints,
        forwarded=plant.stats.forwarded,
        signing_refused=sum(s.rx_unsigned + s.rx_bad_signature + s.rx_replayed + s.rx_mavlink1 for s in stats),
        max_parsers=max(len(c.link._parsers) for c in plant.channels),
        max_queue=max_queue,
        rss_growth_mb=_rss_mb() - (rss_warm if rss_warm is not None else _rss_mb()),
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Fuzz the plant's MAVLink intake in process.")
    parser.add_argument("--inputs", type=int, default=10_000_000, help="datagrams to feed (default %(default)d)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--signing", action="store_true", help="the plant holds a key, the fuzz does not")
    args = parser.parse_args(argv)
    key = bytes(range(32)) if args.signing else None
    report = asyncio.run(fuzz_plant(args.inputs, args.seed, key, progress=True))
    print(report, f"{report.inputs_per_second:.0f} inputs/s", sep="\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
