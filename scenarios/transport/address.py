"""Where dctsim may talk: this machine's loopback, and only that unless the user allows more."""

from __future__ import annotations

import ipaddress

LOOPBACK_NAMES = {"localhost", "127.0.0.1", "::1"}
#: set to 1 (`dctsim --allow-remote`) to let a --bus or --host reach beyond this machine
ALLOW_REMOTE_ENV = "DCTSIM_ALLOW_REMOTE"


def is_loopback(host: str) -> bool:
    """``host`` (a name or an address) is this machine's loopback: the only place dctsim talks to."""
    if host in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False
