import os

import pytest

#: The 60 s scenario runs cost 10–40 s of CPU each; they run when this is set to 1.
SLOW_TESTS = os.environ.get("FCSERVICE_SLOW_TESTS") == "1"


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "slow: full 60 s scenario runs (set FCSERVICE_SLOW_TESTS=1 to run them)")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if SLOW_TESTS:
        return
    skip = pytest.mark.skip(reason="full 60 s scenario runs: set FCSERVICE_SLOW_TESTS=1")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
