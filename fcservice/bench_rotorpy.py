"""The laws flown in rotorpy against its SE3 controller: ``python -m fcservice.bench_rotorpy``.

Every tuned law × {rotorpy's Hummingbird, Crazyflie} × {still air, constant 2 m/s wind along x,
sinusoidal wind} × {cmd_ctbm (torque output), cmd_ctatt (attitude output through rotorpy's
attitude loop)}, rotorpy's SE3Control beside on each vehicle and wind, on a 1 m circle (5 s
period) with aero drag on; per cell the position RMSE over the flight, and whether it crashed
(non-finite state or 4 m off: `fcservice.adapters.rotorpy.fly`) or the library's divergence
guard fired. One JSON line per cell goes to ``--out`` as it finishes (a long run can be read
while it goes); a table is printed at the end.

rotorpy's ``Multirotor`` is integrated with solve_ivp's RK23 from a first step of one control
period (its default RK45 costs 1.6× as much for the same trajectories), the control period
1/250 s (the rate the tuned presets were made for), the same for SE3.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fcservice.control.laws import LAWS

VEHICLES = ("hummingbird", "crazyflie")
WINDS = ("still", "constant", "sinusoidal")
ABSTRACTIONS = ("cmd_ctbm", "cmd_ctatt")
RATE_HZ = 250.0
DURATION = 30.0


def _quad_params(vehicle: str) -> dict[str, Any]:
    if vehicle == "hummingbird":
        from rotorpy.vehicles.hummingbird_params import quad_params
    else:
        from rotorpy.vehicles.crazyflie_params import quad_params
    return dict(quad_params)


def _wind(name: str) -> Any:
    from rotorpy.wind.default_winds import ConstantWind, NoWind, SinusoidWind

    if name == "still":
        return NoWind()
    if name == "constant":
        return ConstantWind(2.0, 0.0, 0.0)
    # 2 m/s amplitude on x and y at 0.2 and 0.3 Hz (gusts slower than the circle, not in phase)
    return SinusoidWind(amplitudes=np.array([2.0, 2.0, 0.0]), frequencies=np.array([0.2, 0.3, 0.0]))


def fly_cell(law: str, vehicle: str, wind: str, abstraction: str, duration: float) -> dict[str, Any]:
    """One cell of the table (``law="se3"``: rotorpy's SE3Control, commanding rotor speeds)."""
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.trajectories.circular_traj import ThreeDCircularTraj
    from rotorpy.vehicles.multirotor import Multirotor

    from fcservice.adapters.rotorpy import RotorpyController, fly, hover_rotor_speed

    params = _quad_params(vehicle)
    trajectory = ThreeDCircularTraj(radius=np.array([1.0, 1.0, 0.0]), freq=np.array([0.2, 0.2, 0.0]))
    start = trajectory.update(0.0)
    initial = {"x": np.array(start["x"], dtype=float), "v": np.array(start["x_dot"], dtype=float),
               "q": np.array([0.0, 0.0, 0.0, 1.0]), "w": np.zeros(3), "wind": np.zeros(3),
               "rotor_speeds": np.full(4, hover_rotor_speed(params))}
    se3 = law == "se3"
    model = Multirotor(params, initial_state=initial, control_abstraction="cmd_motor_speeds" if se3 else abstraction,
                       aero=True, integrator_kwargs={"method": "RK23", "first_step": 1.0 / RATE_HZ})
    controller = SE3Control(params) if se3 else RotorpyController(params, abstraction, law=law, preset="tuned",
                                                                  rate_hz=RATE_HZ)
    started = time.perf_counter()
    flight = fly(model, controller, trajectory, _wind(wind), duration, 1.0 / RATE_HZ)
    return {"law": law, "vehicle": vehicle, "wind": wind, "abstraction": "cmd_motor_speeds" if se3 else abstraction,
            "rmse_m": flight.rmse, "crashed": flight.crashed, "diverged": flight.diverged,
            "seconds": float(flight.t[-1]), "wall_s": time.perf_counter() - started}


def table(rows: list[dict[str, Any]]) -> str:
    """Markdown: one line per law × abstraction, a column per vehicle × wind (RMSE in mm;
    CRASH / a † for a guard verdict)."""
    columns = [(v, w) for v in VEHICLES for w in WINDS]
    cells = {(r["law"], r["abstraction"], r["vehicle"], r["wind"]): r for r in rows}
    lines = ["| law | abstraction | " + " | ".join(f"{v} {w}" for v, w in columns) + " |",
             "|---|---|" + "---|" * len(columns)]
    for law, abstraction in dict.fromkeys((r["law"], r["abstraction"]) for r in rows):
        values = []
        for v, w in columns:
            r = cells.get((law, abstraction, v, w))
            if r is None:
                values.append("–")
            elif r["crashed"]:
                values.append(f"CRASH ({r['crashed']})")
            else:
                values.append(f"{1000 * r['rmse_m']:.1f}" + (" †" if r["diverged"] else ""))
        lines.append(f"| {law} | {abstraction} | " + " | ".join(values) + " |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m fcservice.bench_rotorpy", description=__doc__.splitlines()[0])
    parser.add_argument("--laws", nargs="+", default=[*LAWS, "se3"], choices=[*LAWS, "se3"])
    parser.add_argument("--vehicles", nargs="+", default=list(VEHICLES), choices=VEHICLES)
    parser.add_argument("--winds", nargs="+", default=list(WINDS), choices=WINDS)
    parser.add_argument("--abstractions", nargs="+", default=list(ABSTRACTIONS), choices=ABSTRACTIONS)
    parser.add_argument("--duration", type=float, default=DURATION, help="seconds per flight (default 30)")
    parser.add_argument("--out", type=Path, default=Path("rotorpy_table.jsonl"), help="JSON lines, appended")
    parser.add_argument("--table", action="store_true", help="only print the table of --out")
    args = parser.parse_args(argv)
    if not args.duration > 0:
        print("fcservice.bench_rotorpy: --duration must be > 0 s", file=sys.stderr)
        return 2
    if not args.table:
        try:
            import rotorpy  # noqa: F401
        except ImportError:
            print("fcservice.bench_rotorpy: rotorpy is not installed (pip install -e '.[rotorpy]')", file=sys.stderr)
            return 2
        for vehicle in args.vehicles:
            for wind in args.winds:
                for law in args.laws:
                    for abstraction in args.abstractions if law != "se3" else ABSTRACTIONS[:1]:
                        row = fly_cell(law, vehicle, wind, abstraction, args.duration)
                        print(json.dumps(row), flush=True)
                        with args.out.open("a") as out:
                            out.write(json.dumps(row) + "\n")
    if not args.out.exists():
        print(f"fcservice.bench_rotorpy: no results in {args.out}", file=sys.stderr)
        return 2
    rows = [json.loads(line) for line in args.out.read_text().splitlines() if line.strip()]
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
