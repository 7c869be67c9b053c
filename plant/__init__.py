"""The simulated quadrotor and its emulated PX4-like autopilot.

Importing it does no work: the command line (`plant.cli`) points numba's kernel cache at its
folder (`plant.kernel_cache`) before the first kernel is imported."""
