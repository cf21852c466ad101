"""Where dctsim may talk: this machine's loopback, and only that unless the user allows more — proven on the
address a name resolves to, and connected to by that address (a name is not looked up twice). The only name
resolved is ``localhost`` (RFC 6761: answered on this machine); any other name is refused unresolved, so
checking a value never sends a DNS query off the machine."""

from __future__ import annotations

import ipaddress
import re
import socket
from urllib.parse import urlsplit

#: set to 1 (`dctsim --allow-remote`) to let a --bus or --host reach beyond this machine
ALLOW_REMOTE_ENV = "DCTSIM_ALLOW_REMOTE"
#: URL schemes that reach a host over IP (pyserial's socket:// and rfc2217://, the web's and python-can's)
NETWORK_SCHEMES = frozenset({"socket", "rfc2217", "tcp", "udp", "ws", "wss", "http", "https"})
#: pyserial's URL schemes that wrap another URL (spy://socket://HOST:PORT)
WRAPPING_SCHEMES = frozenset({"spy"})
_URL = re.compile(r"([A-Za-z][A-Za-z0-9+.-]*)://")


def loopback_address(host: str) -> str | None:
    """The loopback address ``host`` stands for (itself if it is one), or None when it is not this
    machine's loopback: ``localhost`` counts only if every address it resolves to is a loopback address."""
    name = host.strip("[]")
    try:
        return name if ipaddress.ip_address(name).is_loopback else None
    except ValueError:
        pass
    if name.lower().rstrip(".") != "localhost" and not name.lower().rstrip(".").endswith(".localhost"):
        return None
    try:
        infos = socket.getaddrinfo(name, None, proto=socket.IPPROTO_TCP)
    except (OSError, UnicodeError):
        return None
    addresses = [str(info[4][0]).split("%")[0] for info in infos]
    if not addresses or not all(ipaddress.ip_address(a).is_loopback for a in addresses):
        return None
    return sorted(addresses, key=lambda a: ":" in a)[0]  # IPv4 first: the local bus listens on 127.0.0.1


def is_loopback(host: str) -> bool:
    """``host`` (a name or an address) is this machine's loopback: the only place dctsim talks to."""
    return loopback_address(host) is not None


def remote_hosts(value: str) -> list[str]:
    """The hosts the URLs in ``value`` reach over the network that are not this machine's loopback (a
    ``spy://`` URL's inner one included); a URL whose host cannot be read counts as remote."""
    out: list[str] = []
    for match in _URL.finditer(value):
        scheme = match.group(1).lower()
        rest = value[match.end() :]
        if scheme in WRAPPING_SCHEMES or scheme not in NETWORK_SCHEMES:  # a wrapped URL is matched next
            continue
        try:
            parts = urlsplit(f"{scheme}://{rest}")
            host = parts.hostname
            has_user = parts.username is not None or parts.password is not None
        except ValueError:
            host, has_user = None, False
        if host is None or has_user or not is_loopback(host):
            out.append(host or rest[:60])
    return out
