"""Loopback only, proven on the address: every form of --bus (and a scenario's ``bus``) that would reach
another host — a serial port that is a TCP socket (pyserial's socket://, rfc2217://, spy://), a host option,
a local bus URL with a user part — is refused in one line unless --allow-remote, and checking one never
looks a name up (no DNS query leaves the machine): only ``localhost`` is resolved, and proven."""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest

from dctsim.ground.errors import BusError
from dctsim.scenarios.transport.bus import parse_bus

FAR = [
    "slcan:socket://10.0.0.1:3333",
    "slcan:socket://example.com:3333",
    "serial:rfc2217://192.0.2.1:2217",
    "robotell:socket://192.0.2.9:1",
    "seeedstudio:spy://socket://8.8.8.8:1",
    "serial:socket://[2001:db8::1]:7",
    "socketcand:vcan0,host=example.com",
    "slcan:/dev/ttyUSB0,address=192.0.2.3",
    "remote:ws://192.0.2.7:54701/",
    "ws://example.com:54701/",
    "ws://x@127.0.0.1:54701/",
    "ws://127.0.0.1:54701/?to=far",
]


@pytest.fixture
def lookups(monkeypatch):
    names: list[str] = []
    real = socket.getaddrinfo

    def recording(host, *args, **kwargs):
        names.append(host)
        return real(host, *args, **kwargs)

    monkeypatch.setattr(socket, "getaddrinfo", recording)
    return names


@pytest.mark.parametrize("spec", FAR)
def test_a_bus_that_would_reach_another_host_is_refused_without_a_lookup(spec, lookups, monkeypatch):
    monkeypatch.delenv("DCTSIM_ALLOW_REMOTE", raising=False)
    with pytest.raises(BusError) as refused:
        parse_bus(spec)
    assert "\n" not in str(refused.value)
    assert set(lookups) <= {"localhost"}


@pytest.mark.parametrize(
    "spec, channel",
    [
        ("ws://localhost:54701/", "ws://127.0.0.1:54701/"),
        ("ws://[::1]:54701/", "ws://[::1]:54701/"),
        ("dctsim:ws://127.0.0.1:5/", "ws://127.0.0.1:5/"),
        ("slcan:socket://127.0.0.1:3333", "socket://127.0.0.1:3333"),
        ("serial:spy://socket://localhost:7", "spy://socket://localhost:7"),
        ("slcan:loop://", "loop://"),
        ("slcan:/dev/ttyACM0", "/dev/ttyACM0"),
    ],
)
def test_a_bus_on_this_machine_is_taken_and_a_local_bus_connects_to_the_proven_address(spec, channel):
    assert parse_bus(spec)["channel"] == channel


def test_localhost_counts_only_when_every_address_it_resolves_to_is_loopback(monkeypatch):
    from dctsim.scenarios.transport.address import loopback_address, remote_hosts

    monkeypatch.setattr(
        socket,
        "getaddrinfo",
        lambda *a, **k: [(0, 0, 0, "", ("127.0.0.1", 0)), (0, 0, 0, "", ("10.1.2.3", 0))],
    )
    assert loopback_address("localhost") is None
    assert remote_hosts("socket://localhost:1") == ["localhost"]


def test_with_allow_remote_the_user_may_reach_another_host(monkeypatch):
    monkeypatch.setenv("DCTSIM_ALLOW_REMOTE", "1")
    assert parse_bus("slcan:socket://10.0.0.1:3333")["channel"] == "socket://10.0.0.1:3333"


def test_a_bus_nested_or_long_is_one_line():
    assert parse_bus("dctsim:" * 100 + "ws://127.0.0.1:9/")["channel"] == "ws://127.0.0.1:9/"
    with pytest.raises(BusError, match="is no bus"):
        parse_bus("dctsim:" * 10_000 + "ws://127.0.0.1:9/")


def test_a_scenarios_bus_that_reaches_another_host_ends_the_run_in_one_line_before_it_starts(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('[plant]\nclutch = "wet"\n[run]\nclock = "lockstep"\nbus = "slcan:socket://10.0.0.1:1"\n')
    proc = subprocess.run(
        [sys.executable, "-m", "dctsim", "run", str(path), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "beyond this machine" in proc.stderr
