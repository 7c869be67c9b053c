"""One MAVLink 2 endpoint on one asyncio socket, with pymavlink's generated dialect as the codec.

The shell both processes share (the plant's two SITL links, the service's link to the vehicle):
the endpoint (:mod:`plant.link.endpoint`), its URLs (:mod:`plant.link.urls`), MAVLink 2
signing (:mod:`plant.link.signing`) and telemetry logs (:mod:`plant.link.tlog`). Everything
public is importable from here.

Example::

    link = await MavlinkLink.open("udpin:127.0.0.1:14540", system=1, component=191)
    link.send(link.mav.heartbeat_encode(18, 8, 0, 0, 4))
    async for rx in link.messages():
        print(rx.msg.get_type(), rx.addr)
"""

from plant.link.endpoint import LinkStats, MavlinkLink, Received
from plant.link.signing import UNSIGNED_ALLOWED, SigningKeyError, load_signing_key
from plant.link.tlog import TlogWriter, read_tlog
from plant.link.urls import LinkAddress, LinkUrlError, free_local_port, parse_url

__all__ = [
    "LinkAddress",
    "LinkStats",
    "LinkUrlError",
    "MavlinkLink",
    "Received",
    "SigningKeyError",
    "TlogWriter",
    "UNSIGNED_ALLOWED",
    "free_local_port",
    "load_signing_key",
    "parse_url",
    "read_tlog",
]
