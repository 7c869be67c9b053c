"""``fcplant``: the simulated quadrotor behind its PX4-like autopilot, on the PX4 SITL ports.

With no arguments it runs in real time, sending to 127.0.0.1:14540 (offboard API) and
127.0.0.1:14550 (ground station), like ``make px4_sitl``. ``--lockstep`` makes the physics
advance one control period per setpoint, for deterministic runs as fast as both sides go.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import time
from typing import TYPE_CHECKING, NoReturn, Sequence

from plant import catalogue
from plant.kernel_cache import use_kernel_cache

if TYPE_CHECKING:
    from plant.autopilot.server import PlantConfig, PlantServer

# The parser reads only `plant.catalogue`: `fcplant --help` imports no physics, numba or
# pymavlink, asyncio. What runs the plant is imported once `main` has set numba's cache up.

__all__ = ["build_parser", "config_from_args", "main"]

_EPILOG = """\
ports (PX4 SITL): the API link sends to 127.0.0.1:14540 from local port 14580, the GCS link
sends to 127.0.0.1:14550 from local port 18570; each also answers whoever writes to it. The
local ports follow --api/--gcs as PX4 SITL's instances do (--api :14541 → bind 14581, GCS
bind 18571), so a second vehicle or a PX4 SITL instance never clashes; --api-bind/--gcs-bind
override them. --api/--gcs also take a full link URL (udpin:HOST:PORT,
udpout:HOST:PORT[?bind=HOST:PORT], tcp:HOST:PORT). Scenarios: {names}, or a path to a .toml file.

fidelity: px4 is the autopilot as measured on PX4 SITL (docs/px4.md): boots in AUTO.LOITER,
ODOMETRY from an estimator model once per estimator cycle (~125 Hz), velocity in LOCAL_NED,
PX4's land detector (disarm refused until landed), body rates as a second rate setpoint, two
acks per mode command, no torque setpoints, MAV_CMD_USER_1 unsupported. --extension torque
adds what PX4 has not (torque setpoints, MAV_CMD_USER_1 scenario start), advertised in
AUTOPILOT_VERSION (capability 1024). ideal is the plant before those measurements.

autopilot: px4 (the default) speaks PX4's dialect at --fidelity. ardupilot speaks ArduCopter's
as measured on ArduCopter SITL (docs/ardupilot.md): HEARTBEAT autopilot 3 with Copter mode
numbers (boots in STABILIZE 0; GUIDED 4, LAND 9, GUIDED_NOGPS 20), one ack per command (4 FAILED
when refused), arming only once the EKF is ready (SIM_EKF_READY_S, 29 s; ARMING_SKIPCHK -1: 9 s),
SET_ATTITUDE_TARGET thrust a climb-rate demand unless GUID_OPTIONS bit 3 (8), GUID_TIMEOUT,
SET_POSITION_TARGET_LOCAL_NED in GUIDED once airborne (NAV_TAKEOFF first), nothing streamed until
SET_MESSAGE_INTERVAL (ODOMETRY denied), PARAM_VALUE C-cast, LAND disarming after touchdown. It
has one behaviour, so --fidelity and --extension are refused with it; its API link sends to
127.0.0.1:14550 (ArduPilot SITL's SERIAL0) unless --api says otherwise, and the GCS link is off
unless --gcs is given.
"""


class _Parser(argparse.ArgumentParser):
    """argparse that reports a bad option in one line (exit 2), without the usage block."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="fcplant",
        description="Simulated quadrotor (thesis model) behind a PX4-like autopilot, over MAVLink 2.",
        epilog=_EPILOG.format(names=", ".join(catalogue.scenario_names())),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    links = parser.add_argument_group("links")
    links.add_argument("--api", metavar="HOST:PORT",
                       help="where the offboard API link sends (default 127.0.0.1:14540; ardupilot: 14550)")
    links.add_argument("--api-bind", metavar="HOST:PORT",
                       help="local address of the API link (default 0.0.0.0 and --api's port + 40: 14580; port 0: any)")
    links.add_argument("--gcs", metavar="HOST:PORT",
                       help="where the ground-station link sends (default 127.0.0.1:14550; ardupilot: off)")
    links.add_argument("--gcs-bind", metavar="HOST:PORT",
                       help="local address of the GCS link (default 0.0.0.0:18570, shifted by --api's and "
                            "--gcs's offsets from 14540 and 14550; port 0: any)")
    links.add_argument("--no-gcs", action="store_true", help="run without the GCS link")
    links.add_argument("--tlog", metavar="FILE", help="record every frame sent and received to a .tlog")
    links.add_argument("--signing-key", metavar="FILE", default=os.environ.get("FC_SIGNING_KEY_FILE") or None,
                       help="MAVLink 2 signing: FILE holds the 32-byte secret as 64 hex characters; frames sent "
                            "are signed, unsigned ones (but HEARTBEAT), bad signatures, replays and MAVLink 1 "
                            "are refused and counted (default: $FC_SIGNING_KEY_FILE, if set)")
    links.add_argument("--api-rate-limit", metavar="N", type=float, default=20_000.0,
                       help="frames/s each peer may send on the API link, the rest dropped and counted "
                            "(default %(default)g; 0: no limit)")
    links.add_argument("--gcs-rate-limit", metavar="N", type=float, default=1_000.0,
                       help="frames/s each peer may send on the GCS link (default %(default)g; 0: no limit)")
    clock = parser.add_argument_group("clock")
    clock.add_argument("--lockstep", action="store_true",
                       help="advance the physics one control period per setpoint received (deterministic)")
    clock.add_argument("--rate", metavar="HZ", type=float, default=250.0,
                       help="control rate: one control period = 1/HZ (default %(default)g)")
    clock.add_argument("--lockstep-wait", metavar="S", type=float, default=0.2,
                       help="wall time without setpoints after which lockstep falls back to real time "
                            "(default %(default)g)")
    physics = parser.add_argument_group("vehicle")
    physics.add_argument("--scenario", metavar="NAME|FILE",
                         help="the world to simulate (disturbances, changes) from MAV_CMD_USER_1 on")
    physics.add_argument("--model", choices=catalogue.MODELS, default="newton-euler",
                         help="dynamics model (default %(default)s)")
    physics.add_argument("--rig", choices=catalogue.RIGS,
                         help="free flight or the attitude gimbal (default: the scenario's, else free)")
    physics.add_argument("--dt", metavar="S", type=float, default=1e-3,
                         help="physics step, RK4 (default %(default)g)")
    physics.add_argument("--no-disturbances", action="store_true",
                         help="fly the scenario's world without its disturbances and changes")
    autopilot = parser.add_argument_group("autopilot")
    autopilot.add_argument("--autopilot", choices=catalogue.AUTOPILOTS, default="px4",
                           help="the dialect: px4 (at --fidelity) or ardupilot (ArduCopter as measured on its "
                                "SITL; see below) (default %(default)s)")
    autopilot.add_argument("--fidelity", choices=catalogue.FIDELITIES,
                           help="px4 dialect: px4 = behave as PX4 SITL does, as measured; ideal = exact state, no "
                                f"land detector, torque setpoints built in (default {catalogue.DEFAULT_FIDELITY})")
    autopilot.add_argument("--extension", choices=catalogue.EXTENSIONS, action="append", default=[],
                           help="a non-PX4 extension at px4 fidelity: torque = SET_ACTUATOR_CONTROL_TARGET "
                                "and MAV_CMD_USER_1 (scenario time 0), advertised in AUTOPILOT_VERSION")
    autopilot.add_argument("--estimator", choices=catalogue.ESTIMATORS,
                           help="what ODOMETRY reports: model = PX4-like estimate (bias, drift, noise, delay), "
                                "truth = the exact state (default: model at px4 fidelity, truth at ideal)")
    autopilot.add_argument("--estimator-seed", metavar="N", type=int, default=0,
                           help="seed of the estimator model's errors (default %(default)s)")
    autopilot.add_argument("--attitude-bandwidth", metavar="RAD_S", type=float,
                           help="place the roll/pitch attitude loop at this bandwidth for the vehicle's motor "
                                "lag (MC_ROLL_P/MC_PITCH_P read it back; default: PX4's MC_* gains, ~6.4 rad/s)")
    return parser


_API_PORT, _GCS_PORT = 14540, 14550                # where PX4 SITL instance 0 sends
_API_BIND_PORT, _GCS_BIND_PORT = 14580, 18570      # and from where


def _port(text: str) -> int | None:
    port = text.rpartition(":")[2]
    return int(port) if port.isdigit() else None


def default_binds(api: str, gcs: str) -> tuple[str, str]:
    """The local addresses PX4 SITL would use with these destinations: each port shifted by the
    destinations' offsets from instance 0's (14540, 14550); port 0 (any) where that leaves 1..65535."""
    api_port, gcs_port = _port(api), _port(gcs)
    offset = api_port - _API_PORT if api_port is not None else 0
    gcs_offset = gcs_port - _GCS_PORT if gcs_port is not None else 0

    def bind(port: int) -> str:
        return f"0.0.0.0:{port if 1 <= port <= 65535 else 0}"

    return bind(_API_BIND_PORT + offset), bind(_GCS_BIND_PORT + offset + gcs_offset)


def _link_url(value: str, bind: str, option: str) -> str:
    """A HOST:PORT option (with its bind option) as a link URL; a full URL passes unchanged."""
    from plant.link import LinkUrlError, parse_url

    if value.split(":", 1)[0] in ("udpin", "udpout", "udp", "tcp"):
        parse_url(value)
        return value
    for name, text in ((option, value), (f"{option}-bind", bind)):
        host, _, port = text.rpartition(":")
        if not host or not port.isdigit() or int(port) > 65535:
            raise LinkUrlError(f"{name} {text!r} is not HOST:PORT")
    if value.rpartition(":")[2] == "0":
        raise LinkUrlError(f"{option} {value!r}: the port to send to cannot be 0")
    return f"udpout:{value}?bind={bind}"


def config_from_args(args: argparse.Namespace) -> PlantConfig:
    """The plant's configuration from parsed options; ValueError for values that cannot work."""
    from plant.autopilot.server import PlantConfig
    from plant.link import load_signing_key

    if args.dt <= 0.0 or args.dt > 0.01:
        raise ValueError(f"--dt {args.dt:g}: the physics step must be in (0, 0.01] s")
    if args.attitude_bandwidth is not None and not (math.isfinite(args.attitude_bandwidth)
                                                    and args.attitude_bandwidth > 0.0):
        raise ValueError(f"--attitude-bandwidth {args.attitude_bandwidth:g}: must be a positive number of rad/s")
    if args.lockstep_wait <= 0.0:
        raise ValueError(f"--lockstep-wait {args.lockstep_wait:g}: must be positive")
    for option, limit in (("--api-rate-limit", args.api_rate_limit), ("--gcs-rate-limit", args.gcs_rate_limit)):
        if not (limit == 0.0 or limit >= 1.0):
            raise ValueError(f"{option} {limit:g}: give at least 1 frame/s, or 0 for no limit")
    ardupilot = args.autopilot == "ardupilot"
    if ardupilot and (args.fidelity is not None or args.extension):
        option = "--fidelity" if args.fidelity is not None else "--extension"
        raise ValueError(f"{option} is for the px4 dialect; --autopilot ardupilot is ArduCopter as measured")
    api = args.api or ("127.0.0.1:14550" if ardupilot else "127.0.0.1:14540")
    gcs = args.gcs or (None if ardupilot else "127.0.0.1:14550")
    api_bind, gcs_bind = default_binds(api, gcs or "127.0.0.1:14550")
    return PlantConfig(
        api=_link_url(api, args.api_bind or api_bind, "--api"),
        gcs=None if args.no_gcs or gcs is None else _link_url(gcs, args.gcs_bind or gcs_bind, "--gcs"),
        lockstep=args.lockstep,
        rate_hz=args.rate,
        lockstep_wait_s=args.lockstep_wait,
        scenario=args.scenario,
        model=args.model,
        rig=args.rig,
        dt=args.dt,
        disturbances=not args.no_disturbances,
        tlog=args.tlog,
        signing_key=load_signing_key(args.signing_key) if args.signing_key is not None else None,
        api_rx_limit_hz=args.api_rate_limit or None,
        gcs_rx_limit_hz=args.gcs_rate_limit or None,
        fidelity=args.fidelity or catalogue.DEFAULT_FIDELITY,
        autopilot=args.autopilot,
        extensions=tuple(dict.fromkeys(args.extension)),
        estimator=args.estimator,
        estimator_seed=args.estimator_seed,
        attitude_bandwidth=args.attitude_bandwidth,
    )


def _banner(config: PlantConfig, server: PlantServer) -> str:
    from plant.link import parse_url

    clock = "lockstep (one control period per setpoint)" if config.lockstep else "real time"
    simulator = server.core.simulator
    scenario = simulator.scenario.name if simulator.scenario is not None else "none"
    lines = [
        f"fcplant: quadrotor 1/1 ({'ArduCopter' if server.fidelity.ardupilot else 'PX4'}-like), {simulator.model} model, {simulator.rig} rig, "
        f"scenario {scenario}, {config.rate_hz:g} Hz control, dt {simulator.dt:g} s, clock {clock}",
        f"  autopilot {config.autopilot}, fidelity {server.fidelity.name}, estimator {config.estimator_kind}, extensions: "
        f"{', '.join(sorted(server.extensions)) or 'none'}",
        f"  API link: {config.api}",
        f"  GCS link: {config.gcs or 'off'}",
        f"  MAVLink 2 signing: {'on (unsigned frames but HEARTBEAT refused)' if config.signing_key else 'off'}",
    ]
    if config.gcs is not None:
        gcs = parse_url(config.gcs)
        lines.append(f"  ground station: listen on UDP {gcs.port} (QGroundControl does on 14550 by itself), "
                     f"e.g. mavproxy.py --master=udpin:0.0.0.0:{gcs.port}")
    api = parse_url(config.api) if config.api else None
    if api is not None:
        lines.append(f"  offboard program: listen on udpin://0.0.0.0:{api.port} (MAVSDK, fcservice run)")
    lines.append("  Ctrl-C stops.")
    return "\n".join(lines)


async def _run(config: PlantConfig) -> None:
    import asyncio

    from plant.autopilot.server import PlantServer
    from plant.warm_up import warm_up

    # before the clock starts: a real-time plant must not fall behind while numba compiles
    started = time.perf_counter()
    warm_up()
    print(f"fcplant: physics kernels ready in {time.perf_counter() - started:.1f} s", flush=True)
    server = PlantServer(config, print_line=lambda line: print(f"fcplant: {line}", flush=True))
    await server.open()
    print(_banner(config, server), flush=True)
    serving = asyncio.current_task()
    assert serving is not None
    # docker stop / kill send SIGTERM, Ctrl-C SIGINT: both shut down cleanly. SIGINT is handled
    # here, not left to Python: a process started in the background of a shell without job
    # control inherits SIGINT ignored, and Python then never raises KeyboardInterrupt (the
    # compose test's SIGINT left such a plant running).
    loop = asyncio.get_running_loop()
    for stop in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(stop, serving.cancel)
    try:
        await server.serve()
    except asyncio.CancelledError:
        pass


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    use_kernel_cache("plant")
    import asyncio  # not before: `--help` and a bad option exit without it

    try:
        config = config_from_args(args)
        asyncio.run(_run(config))
    except KeyboardInterrupt:
        return 0
    except (ValueError, OSError) as exc:  # LinkUrlError, ScenarioError, ParameterError, ...
        print(f"fcplant: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
