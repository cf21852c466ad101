"""The local bus: a python-can-remote server on 127.0.0.1, in a process of its own.

``python -m dctsim.scenarios.wirings.localbus --port 0`` binds a free port and prints one line ``BUS ws://127.0.0.1:PORT/``
when it is accepting clients (the runner reads that line; ``dctsim bus`` prints it for the user).
The server's own defects (default bind 0.0.0.0, server-side cyclic tasks) are avoided here and in
:mod:`scenarios.wirings.remote`.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

import can
from can_remote.server import ClientRequestHandler, RemoteServer, RemoteServerError, RemoteServerProtocol
from can_remote.websocket import WebSocket, WebsocketClosed, get_accept_key

from dctsim.scenarios.wirings.bus import is_loopback
from dctsim.scenarios.wirings.lifetime import die_with_parent


class _ClientProtocol(RemoteServerProtocol):
    """python-can-remote's per-client protocol, with its bus always shut down when the client goes.

    Upstream, a client that dies (SIGKILL) makes the send thread die on BrokenPipe before it shuts its bus
    down; the virtual channel then keeps that client's receive queue and fills it with every frame for as
    long as the server runs (≈ 0.7 MB/s at the rig's bus load)."""

    running: bool

    def _send_to_client(self) -> None:
        try:
            while self.running:
                msg = self.bus.recv(0.5)
                if msg is not None:
                    self.send_msg(msg)
        except (OSError, WebsocketClosed, can.CanError):
            self.running = False  # the client is gone: stop receiving for it
        finally:
            self.bus.shutdown()

    def run(self) -> None:
        try:
            super().run()
        finally:
            self.running = False
            self.bus.shutdown()  # idempotent; covers a send thread that never started


class _ClientHandler(ClientRequestHandler):
    def start_websocket(self) -> None:
        self.send_response(101)
        self.send_header("Upgrade", "WebSocket")
        self.send_header("Connection", "Upgrade")
        self.send_header("Sec-WebSocket-Accept", get_accept_key(self.headers["Sec-WebSocket-Key"]))
        offered = [p.strip() for p in self.headers.get("Sec-WebSocket-Protocol", "can.json.v1").split(",")]
        name = "can.binary+json.v1" if "can.binary+json.v1" in offered else "can.json.v1"
        self.send_header("Sec-WebSocket-Protocol", name)
        self.end_headers()
        try:
            protocol = _ClientProtocol(self.server.config, WebSocket(None, name, sock=self.request))
        except (OSError, WebsocketClosed, RemoteServerError):
            return  # a client that left (or never asked for a bus) during the handshake
        clients = self.server.clients
        clients.append(protocol)
        try:
            protocol.run()
        finally:
            clients.remove(protocol)


def make_server(host: str = "127.0.0.1", port: int = 0) -> RemoteServer:
    """A server whose clients all share one python-can ``virtual`` channel private to this server."""
    server = RemoteServer(host=host, port=port, interface="virtual", channel=f"dctsim-{id(object())}")
    server.RequestHandlerClass = _ClientHandler
    return server


def url_of(server: RemoteServer) -> str:
    host, port = server.server_address[:2]
    host = f"[{host}]" if ":" in host else host
    return f"ws://{host}:{port}/"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dctsim.scenarios.wirings.localbus")
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=0)
    ap.add_argument("--allow-remote", action="store_true")
    args = ap.parse_args(argv)
    die_with_parent()
    if not is_loopback(args.host):
        if not args.allow_remote:
            print(
                f"error: local bus: --host {args.host} is not a loopback address; binding it makes the bus "
                f"reachable from other hosts and needs --allow-remote",
                file=sys.stderr,
            )
            return 2
        print(
            f"warning: local bus bound to {args.host}: reachable from other hosts, no authentication",
            file=sys.stderr,
            flush=True,
        )
    try:
        server = make_server(args.host, args.port)
    except OSError as exc:
        print(
            f"error: local bus: cannot bind {args.host}:{args.port}: {exc.strerror or exc}", file=sys.stderr
        )
        return 2
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.1}, daemon=True)
    thread.start()
    print(f"BUS {url_of(server)}", flush=True)
    stop.wait()
    server.shutdown()
    server.server_close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
