"""Opening a bus from one ``--bus`` value: the local bus, python-can's ``virtual``, SocketCAN, hardware.

Accepted forms::

    ws://127.0.0.1:PORT/            the local bus (scenarios.transport.localbus: python-can-remote's protocol)
    hub:PATH                        a lockstep hub's socket file (scenarios.transport.hub: a rig's own nodes)
    virtual[:CHANNEL]               python-can's in-process bus (threads of one process only)
    socketcan:vcan0                 Linux SocketCAN (vcan or a real interface)
    INTERFACE[:CHANNEL][,key=value…]  any python-can interface, e.g. pcan:PCAN_USBBUS1,bitrate=500000

Only loopback addresses are accepted for the local bus, and an interface that reaches the network
(``udp_multicast``; ``socketcand`` or ``remote`` on another host) only with ``--allow-remote``
(``$DCTSIM_ALLOW_REMOTE=1``): by default dctsim never talks to another host.
"""

from __future__ import annotations

import os
from typing import Any
from urllib.parse import urlparse

import can

from dctsim.ground.errors import BusError
from dctsim.scenarios.transport.address import ALLOW_REMOTE_ENV, is_loopback, loopback_address, remote_hosts

#: python-can interfaces that talk over IP: always to the network (multicast), or to the host they name
NETWORK_INTERFACES = {"udp_multicast": None, "socketcand": "host", "remote": "channel"}
#: options that name a host, whatever the interface
HOST_OPTIONS = frozenset({"host", "ip", "ip_address", "address", "server", "hostname"})
#: a --bus value this long, or nested this deep (dctsim:dctsim:…), is no bus
MAX_SPEC = 1000
#: options python-can takes as whole numbers (bit/s)
INTEGER_OPTIONS = {"bitrate", "data_bitrate", "receive_own_messages_timeout"}


def is_local_bus(spec: str) -> bool:
    return spec.startswith(("ws://", "wss://"))


def parse_bus(spec: str) -> dict[str, Any]:
    """``--bus`` value → keyword arguments for :class:`can.Bus` (``interface``, ``channel``, extras)."""
    spec = (spec or "").strip()
    if not spec:
        raise BusError("--bus: empty value (examples: ws://127.0.0.1:54701/, virtual:dct, socketcan:vcan0)")
    if len(spec) > MAX_SPEC:
        raise BusError(f"--bus: a value of {len(spec)} characters is no bus")
    while spec.startswith("dctsim:") and not spec.startswith("dctsim://"):
        spec = spec[len("dctsim:") :]  # python-can's name of the local bus's interface: the URL follows
    if spec.startswith("hub:"):  # a lockstep hub's socket file (scenarios.transport.hub), given to our nodes
        return {"interface": "dctsim-hub", "channel": spec[4:]}
    if is_local_bus(spec):
        url = urlparse(spec)
        try:
            port = url.port
        except ValueError as exc:  # out of 0–65535, not a number
            raise BusError(f"--bus {spec}: {exc}") from None
        if not url.hostname or port is None:
            raise BusError(
                f"--bus {spec}: a local bus URL needs a host and a port, e.g. ws://127.0.0.1:54701/"
            )
        if url.username is not None or url.password is not None or url.query or url.fragment:
            raise BusError(f"--bus {spec}: a local bus URL is ws://HOST:PORT/ (no user, query or fragment)")
        address = loopback_address(url.hostname)
        if address is None:
            raise BusError(f"--bus {spec}: only loopback addresses (127.0.0.1, ::1) are allowed")
        host = f"[{address}]" if ":" in address else address
        return {"interface": "dctsim", "channel": f"{url.scheme}://{host}:{port}{url.path or '/'}"}
    head, *extras = spec.split(",")
    interface, _, channel = head.partition(":")
    interface = interface.strip()
    if interface == "dctsim":
        raise BusError(f"--bus {spec}: the dctsim interface takes a local bus URL, ws://127.0.0.1:PORT/")
    if interface not in can.VALID_INTERFACES:
        raise BusError(
            f"--bus {spec}: unknown python-can interface {interface!r} "
            f"(known: {', '.join(sorted(can.VALID_INTERFACES))})"
        )
    kwargs: dict[str, Any] = {"interface": interface}
    if channel:
        kwargs["channel"] = channel
    elif interface == "virtual":
        kwargs["channel"] = "dctsim"
    for item in extras:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise BusError(f"--bus {spec}: option {item!r} is not key=value")
        key, value = key.strip(), value.strip()
        if key in INTEGER_OPTIONS and not value.isdigit():
            raise BusError(f"--bus {spec}: option {key}={value!r} is not a whole number")
        kwargs[key] = int(value) if value.isdigit() else value
    _refuse_network(spec, kwargs)
    return kwargs


def _refuse_network(spec: str, kwargs: dict[str, Any]) -> None:
    """BusError for an interface that reaches beyond this machine, unless the user allowed it."""
    interface = kwargs["interface"]
    if os.environ.get(ALLOW_REMOTE_ENV) == "1":
        return
    for key, value in kwargs.items():  # a serial port that is a TCP socket (pyserial's socket://, rfc2217://)
        if not isinstance(value, str) or key == "interface":
            continue
        far = remote_hosts(value) + ([value] if key in HOST_OPTIONS and not is_loopback(value) else [])
        if far:
            raise BusError(
                f"--bus {spec}: {key} {value!r} reaches beyond this machine ({far[0]}); dctsim talks to "
                f"loopback and local interfaces only (--allow-remote to allow it)"
            )
    if interface not in NETWORK_INTERFACES:
        return
    where = NETWORK_INTERFACES[interface]
    target = str(kwargs.get(where, "")) if where else ""
    host = urlparse(target).hostname if "://" in target else target
    if host and is_loopback(host):
        return
    raise BusError(
        f"--bus {spec}: {interface} reaches beyond this machine; dctsim talks to loopback and local "
        f"interfaces only (--allow-remote to allow it)"
    )


#: what to do when SocketCAN will not open: the kernel has no CAN (errno 97) or no such interface (19)
SOCKETCAN_HINT = (
    " (SocketCAN needs Linux with the can modules; a virtual interface is made with `sudo modprobe vcan && "
    "sudo ip link add dev {channel} type vcan && sudo ip link set up {channel}`; without SocketCAN use the "
    "local bus, --bus local)"
)


def open_bus(spec: str, **extra: Any) -> can.BusABC:
    """Open the bus that ``spec`` names; raises :class:`BusError` with a one-line reason."""
    kwargs = parse_bus(spec)
    kwargs.update(extra)
    interface, channel = kwargs["interface"], kwargs.get("channel")
    try:
        if interface == "dctsim":
            from dctsim.scenarios.transport.remote import (
                LocalBus,  # the class behind the `dctsim` entry point
            )

            kwargs.pop("interface")
            return LocalBus(**kwargs)
        if interface == "dctsim-hub":
            from dctsim.scenarios.transport.hub import HubBus

            kwargs.pop("interface")
            return HubBus(**kwargs)
        return can.Bus(**kwargs)
    except BusError:
        raise
    except Exception as exc:  # python-can backends raise many types (OSError, CanError, ImportError, …)
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        hint = SOCKETCAN_HINT.format(channel=channel or "vcan0") if interface == "socketcan" else ""
        raise BusError(f"--bus {spec}: cannot open: {first}{hint}") from None
