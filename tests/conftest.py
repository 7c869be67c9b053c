"""Session set-up shared by every test directory."""

import time

import pytest
from hypothesis import settings

from fcservice.cli import KERNEL_PACKAGES
from plant.kernel_cache import use_kernel_cache

# hypothesis's default deadline (200 ms per example) is a wall-clock bound, which a loaded machine
# can exceed with correct code (test_dynamics.py had turned it off for its slow properties).
settings.register_profile("loaded-machine", deadline=None)
settings.load_profile("loaded-machine")

# Before any test module imports a kernel, and as `fcservice` keys it: the service and plant
# processes the tests start inherit this folder.
use_kernel_cache(*KERNEL_PACKAGES)


def pytest_sessionstart(session: pytest.Session) -> None:
    # The laws' and the plant's numba kernels compiled (on a fresh clone) or loaded from the
    # cache once, up front: the service and plant processes the tests start then load them
    # in well under their start-up timeouts instead of compiling them side by side.
    from fcservice.control.cascade import warm_up
    from plant.warm_up import warm_up as warm_up_plant

    started = time.perf_counter()
    warm_up()
    warm_up_plant()
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    if reporter is not None:
        reporter.write_line(f"numba kernels ready in {time.perf_counter() - started:.1f} s")
