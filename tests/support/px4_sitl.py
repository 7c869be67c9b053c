"""Starting a PX4 SITL lives in the package now (`fcservice.launchers`); re-exported for the tests."""

from fcservice.launchers import runnable_sitl

__all__ = ["runnable_sitl"]
