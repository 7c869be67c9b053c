import os

import pytest

#: The full 60 s campaign (48 runs, a few minutes on two cores) runs by default, as in CI;
#: FCSERVICE_QUICK_TESTS=1 leaves it out for a quick local iteration.
QUICK = os.environ.get("FCSERVICE_QUICK_TESTS") == "1"


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "slow: full 60 s scenario runs (FCSERVICE_QUICK_TESTS=1 leaves them out)")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if not QUICK:
        return
    skip = pytest.mark.skip(reason="full 60 s scenario runs left out: FCSERVICE_QUICK_TESTS=1")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
