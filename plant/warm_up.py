"""Compile (or load from numba's cache) every plant kernel before the first physics step, so a
real-time plant does not fall behind its clock at start while a compiler runs."""

from __future__ import annotations

from plant.autopilot.core import AttitudeSetpoint, AutopilotCore, PositionSetpoint, TorqueSetpoint
from plant.dynamics import MODELS
from plant.params import VehicleParams
from plant.scenario import RIGS
from plant.simulator import Simulator

__all__ = ["warm_up"]


def warm_up() -> None:
    """A few control periods of every model × rig under every setpoint kind."""
    setpoints = (AttitudeSetpoint((1.0, 0.0, 0.0, 0.0), 0.5), TorqueSetpoint((0.0, 0.0, 0.0), 0.5),
                 PositionSetpoint((0.0, 0.0, 1.0), 0.0), None)
    for model in MODELS:
        for rig in RIGS:
            core = AutopilotCore(Simulator(VehicleParams(), model=model, rig=rig), control_period=1 / 250)
            core.set_armed(True)
            for setpoint in setpoints:
                for _ in range(2):
                    core.step(setpoint)
