"""The client for dctsim's local bus: python-can-remote's ``RemoteBus`` with its defects fixed.

Registered as the python-can interface ``dctsim`` (entry point in pyproject.toml), so any python-can
tool attaches to a running local bus by name::

    python -m can.logger -i dctsim -c ws://127.0.0.1:PORT/ -f run.blf
    python -m can.viewer -i dctsim -c ws://127.0.0.1:PORT/
    cantools monitor -i dctsim -c ws://127.0.0.1:PORT/ dbc/dctsim.dbc

Fixes over python-can-remote 0.3 (measured, see ``docs/design.md``, the local bus):
- receiving goes through ``can.BusABC.recv`` with a ``_recv_internal``, so ``set_filters()`` works;
- cyclic sends use ``BusABC``'s client-side thread, so ``modify_data`` and ``modifier_callback``
  (alive counters, CRCs) work;
- a dead server surfaces as ``can.CanOperationError`` on both receive and send, never as a lost frame.
"""

from __future__ import annotations

from typing import Any

import can
from can_remote.client import RemoteBus
from can_remote.websocket import WebsocketClosed


class LocalBus(RemoteBus):
    """python-can bus on a python-can-remote server (``channel`` = ``ws://127.0.0.1:PORT/``)."""

    # python-can's backend interface: a bus implements _recv_internal (and may implement
    # _send_periodic_internal); RemoteBus overrides recv and the periodic sends instead, so take BusABC's back
    recv = can.BusABC.recv
    _send_periodic_internal = can.BusABC._send_periodic_internal

    def __init__(self, channel: str, **config: Any) -> None:
        try:
            super().__init__(channel, **config)
        except (OSError, WebsocketClosed, can.CanError) as exc:
            raise can.CanInitializationError(f"cannot connect to local bus {channel}: {exc}") from None

    def _recv_internal(self, timeout):
        try:
            event = self.remote_protocol.recv(timeout)
        except WebsocketClosed as exc:
            raise can.CanOperationError(f"local bus {self.channel} closed: {exc}") from None
        except OSError as exc:
            raise can.CanOperationError(f"local bus {self.channel}: {exc}") from None
        if isinstance(event, can.Message):
            return event, False
        return None, False

    def send(self, msg, timeout=None):
        try:
            self.remote_protocol.send_msg(msg)
        except (OSError, WebsocketClosed) as exc:
            raise can.CanOperationError(f"local bus {self.channel}: send failed: {exc}") from None

    def shutdown(self):
        if self._is_shutdown:
            return
        self.stop_all_periodic_tasks()  # before the socket closes, or a cyclic thread sends into it
        try:
            self.remote_protocol.close()
            for _ in range(50):  # drain until the server closes; bounded so a dead peer cannot hang us
                self.remote_protocol.recv(0.1)
        except (WebsocketClosed, OSError, can.CanError):
            pass
        can.BusABC.shutdown(self)
