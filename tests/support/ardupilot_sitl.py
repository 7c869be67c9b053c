"""Starting the prebuilt ArduCopter SITL lives in the package now (`fcservice.launchers`); re-exported
for the tests, as the PX4 one is."""

from fcservice.launchers import ArduPilotSitl

__all__ = ["ArduPilotSitl"]
