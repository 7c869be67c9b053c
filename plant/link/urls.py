"""Link URLs: what :meth:`plant.link.MavlinkLink.open` accepts, parsed, and free local ports.

URLs::

    udpin:HOST:PORT                 bind HOST:PORT, reply to every peer heard
    udpout:HOST:PORT[?bind=H:P]     send to HOST:PORT (and reply to every peer heard); the
                                    local side is H:P, or an ephemeral port
    tcp:HOST:PORT                   TCP client, reconnects when the server goes away
"""

from __future__ import annotations

import socket
from dataclasses import dataclass
from typing import Literal, cast
from urllib.parse import parse_qs

__all__ = ["Address", "LinkAddress", "LinkKind", "LinkUrlError", "free_local_port", "parse_url"]

Address = tuple[str, int]
LinkKind = Literal["udpin", "udpout", "tcp"]


class LinkUrlError(ValueError):
    """A link URL that cannot be used; the message says what a valid one looks like."""


@dataclass(frozen=True)
class LinkAddress:
    """A parsed link URL: ``kind`` with the remote (udpout, tcp) or local (udpin) host and port."""

    kind: LinkKind
    host: str
    port: int
    bind_host: str | None = None
    bind_port: int | None = None

    def __str__(self) -> str:
        text = f"{self.kind}:{self.host}:{self.port}"
        if self.kind == "udpout" and self.bind_host is not None:
            text += f"?bind={self.bind_host}:{self.bind_port}"
        return text


_URL_HELP = "expected udpin:HOST:PORT, udpout:HOST:PORT[?bind=HOST:PORT] or tcp:HOST:PORT"


def _parse_host_port(text: str, url: str) -> tuple[str, int]:
    host, sep, port_text = text.rpartition(":")
    if not sep or not host:
        raise LinkUrlError(f"link {url!r}: {text!r} is not HOST:PORT; {_URL_HELP}")
    try:
        port = int(port_text)
    except ValueError:
        raise LinkUrlError(f"link {url!r}: port {port_text!r} is not a number; {_URL_HELP}") from None
    if not 0 <= port <= 65535:
        raise LinkUrlError(f"link {url!r}: port {port} is outside 0..65535")
    return host, port


def free_local_port(transport: Literal["udp", "tcp"] = "udp", host: str = "127.0.0.1") -> int:
    """A port on `host` that nothing is bound to right now (bound, read, released).

    For starting child processes on ports of their own (the demo, tests, benchmarks); another
    program may still take it before the child binds it, so callers bind promptly.
    """
    kind = socket.SOCK_DGRAM if transport == "udp" else socket.SOCK_STREAM
    with socket.socket(socket.AF_INET, kind) as probe:
        probe.bind((host, 0))
        return int(probe.getsockname()[1])


def parse_url(url: str) -> LinkAddress:
    """Parse a link URL (see the module docstring); ``udp:`` is accepted as ``udpin:``.

    Raises
    ------
    LinkUrlError
        With a message that names the bad part and shows the accepted forms.
    """
    scheme, sep, rest = url.partition(":")
    rest = rest.removeprefix("//")  # MAVSDK spells it udpin://HOST:PORT
    if not sep:
        raise LinkUrlError(f"link {url!r} has no scheme; {_URL_HELP}")
    scheme = {"udp": "udpin"}.get(scheme, scheme)
    if scheme not in ("udpin", "udpout", "tcp"):
        raise LinkUrlError(f"link {url!r}: unknown scheme {scheme!r}; {_URL_HELP}")
    target, _, query = rest.partition("?")
    host, port = _parse_host_port(target, url)
    bind_host: str | None = None
    bind_port: int | None = None
    if query:
        options = parse_qs(query, strict_parsing=False)
        unknown = set(options) - {"bind"}
        if unknown or scheme != "udpout":
            raise LinkUrlError(f"link {url!r}: only udpout takes an option, and only ?bind=HOST:PORT")
        bind_host, bind_port = _parse_host_port(options["bind"][-1], url)
    if scheme in ("udpout", "tcp") and port == 0:
        raise LinkUrlError(f"link {url!r}: a remote port cannot be 0")
    return LinkAddress(cast(LinkKind, scheme), host, port, bind_host, bind_port)
