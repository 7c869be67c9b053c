"""The emulated PX4-like autopilot: pure core (`modes`, `setpoints`, `attitude_loop`,
`position_hold`, `core`, `params`, `telemetry`) and its asyncio shell (`server`).

In-process users (``fcservice.evaluation``) need only :class:`plant.autopilot.core.AutopilotCore`
and the setpoint types; the MAVLink vehicle is :class:`plant.autopilot.server.PlantServer`.
"""
