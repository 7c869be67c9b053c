"""The simulated quadrotor and its emulated PX4-like autopilot."""

from plant.kernel_cache import use_source_keyed_cache

use_source_keyed_cache()
