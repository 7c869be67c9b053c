"""What every section of `fcservice bench` shares: the settings, the targets, progress."""

from __future__ import annotations

import sys

import numpy as np

SCENARIO = "iv-eight"
HEADLINE_LAW = "nnfobc"
BATCH_SIZES = (1, 100, 10_000)
MEMORIES = (100, 1_000, 10_000)
RATE_HZ = 250.0
REALTIME_RATES = (250, 500)
# steps run before timing: the first calls load the kernels and build the laws' states, and
# the first few updates of a new controller are its start transient, not its steady cost
SETTLING_STEPS = 10

#: The targets of issue 7: (figure path, "<=" or ">=", value).
TARGETS: dict[str, tuple[str, float]] = {
    "control_step_us.*.median": ("<=", 50.0),
    "batch_ns_per_run_step.*.10000": ("<=", 1000.0),
    f"sim_realtime_factor.{HEADLINE_LAW}": (">=", 100.0),
    "lockstep_realtime_factor": (">=", 20.0),
    "latency_ms.*.p99": ("<=", 2.0),
    "startup_s.fcservice_help": ("<=", 0.5),
    "startup_s.fcplant_help": ("<=", 0.5),
    "campaign.run_step_us.*.10000": ("<=", 1.0),  # issue 18
    "campaign.projection.projected_8000_runs_min": ("<=", 10.0),
}


class BenchSettings:
    """How long each section runs: ``quick`` for CI (well under a minute), else full."""

    def __init__(self, quick: bool, memory_minutes: float = 10.0) -> None:
        self.quick = quick
        self.control_samples = 100 if quick else 2000
        self.batch_repeats = 2 if quick else 15
        self.fractional_samples = 100 if quick else 2000
        self.physics_steps = 1000 if quick else 20_000
        self.sim_duration_headline: float | None = 1.0 if quick else None  # None: the scenario's 60 s
        self.sim_duration_others = 0.2 if quick else 10.0
        self.peer_duration: float | None = 0.5 if quick else None
        self.mavlink = not quick
        self.mavlink_duration = 60.0
        self.ping_pongs = 500 if quick else 5000
        # the first real-time flight is also the memory flight: RSS after start-up and at its end
        self.memory_flight = 60.0 * memory_minutes


def progress(text: str) -> None:
    print(f"bench: {text}", file=sys.stderr, flush=True)


def median_p99(samples_s: list[float], scale: float) -> dict[str, float]:
    a = np.asarray(samples_s) * scale
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99))}
