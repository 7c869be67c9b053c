"""The simulated quadrotor and its emulated PX4-like autopilot."""
