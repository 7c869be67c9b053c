"""Compile (or load from numba's cache) every plant kernel before the first physics step, so a
real-time plant does not fall behind its clock at start while a compiler runs.

``python -m plant.warm_up`` does it into ``fcplant``'s cache folder (the Docker build)."""

from __future__ import annotations

__all__ = ["warm_up"]


def warm_up() -> None:
    """A few control periods of every model × rig under every setpoint kind."""
    # imported here: `python -m plant.warm_up` sets numba's cache up before the first kernel
    from plant import frames
    from plant.autopilot.core import AutopilotCore
    from plant.autopilot.setpoints import AttitudeSetpoint, PositionSetpoint, TorqueSetpoint
    from plant.catalogue import MODELS, RIGS
    from plant.params import VehicleParams
    from plant.simulator import Simulator

    setpoints = (
        AttitudeSetpoint((1.0, 0.0, 0.0, 0.0), 0.5),
        TorqueSetpoint((0.0, 0.0, 0.0), 0.5),
        PositionSetpoint((0.0, 0.0, 1.0), 0.0),
        None,
    )
    for model in MODELS:
        for rig in RIGS:
            core = AutopilotCore(Simulator(VehicleParams(), model=model, rig=rig), control_period=1 / 250)
            core.set_armed(True)
            for setpoint in setpoints:
                for _ in range(2):
                    core.step(setpoint)
    # what the autopilot's mode changes read (the heading, a level attitude): else the first
    # mode command of a real-time plant waits ~1 s for these kernels (measured: a late ack)
    frames.quat_to_euler(frames.euler_to_quat([0.0, 0.0, 0.0]))


if __name__ == "__main__":
    from plant.kernel_cache import use_kernel_cache

    print(f"plant kernels: {use_kernel_cache('plant')}")
    warm_up()
