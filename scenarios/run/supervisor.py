"""The processes of a run: the local bus server and the node processes, started, watched and stopped.

The local bus is a server for python-can-remote's protocol bound to 127.0.0.1 in a process of its own
(:mod:`scenarios.transport.localbus`); each node is ``python -m dctsim plant|ecu|veh`` with the scenario file
of its run. A node that dies is named with the last line of its stderr; a node the scenario kills (fault
injection) is expected to die and is carried on without.
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

from dctsim.ground.errors import RunError
from dctsim.ground.lifetime import child_env, death_signal_in_child

#: the node → its ``dctsim`` command
NODE_COMMAND = {"GBX": "plant", "TCU": "ecu", "VEH": "veh"}


def startup_timeout(base_s: float) -> float:
    """How long to wait for a process to come up: ``base_s`` (s, what a quiet host needs many times over)
    scaled by the host's load — the 1-minute load average per core, from 1 up to 10 times."""
    try:
        load = os.getloadavg()[0] / (os.cpu_count() or 1)
    except OSError:  # no load average on this system
        load = 1.0
    return base_s * min(10.0, max(1.0, load))


class LocalBusServer:
    """The local bus server as a supervised child process bound to 127.0.0.1."""

    def __init__(self, port: int = 0, timeout_s: float | None = None):
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "dctsim.scenarios.transport.localbus", "--port", str(port)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=child_env(),
            process_group=0,  # a terminal's Ctrl-C reaches the run alone, which stops the bus last
        )
        assert self.proc.stdout is not None and self.proc.stderr is not None
        timeout_s = startup_timeout(20.0) if timeout_s is None else timeout_s
        deadline = time.monotonic() + timeout_s
        line = ""
        while time.monotonic() < deadline:
            # wait for its line at most until the deadline (a readline alone would wait for ever)
            if not select.select([self.proc.stdout], [], [], max(0.0, deadline - time.monotonic()))[0]:
                break
            line = self.proc.stdout.readline()
            if line.startswith("BUS ") or self.proc.poll() is not None:
                break
        if not line.startswith("BUS "):
            err = (self.proc.stderr.read() if self.proc.poll() is not None else "").strip().splitlines()
            self.stop()
            why = err[-1] if err else f"no answer within {timeout_s:g} s"
            raise RunError(f"the local bus server did not start: {why}")
        self.url = line.split()[1]

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        for stream in (self.proc.stdout, self.proc.stderr):
            if stream:
                stream.close()


def last_line(path: Path) -> str:
    """The last non-blank line of a node's stderr file ("" if none)."""
    try:
        lines = [ln for ln in path.read_text(encoding="utf-8", errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return lines[-1].strip() if lines else ""


class Supervisor:
    """The node processes of one run (and the local bus server, if the run started one).

    ``live`` are the nodes still expected to run; ``expected_kills`` those the scenario kills on purpose
    (their death is recorded in ``killed``, name → exit code, and the run goes on without them)."""

    def __init__(self, out: Path, live: tuple[str, ...], expected_kills: set[str], progress=None):
        self.out = out
        self.live = live
        self.expected_kills = expected_kills
        self.progress = progress or (lambda text: None)
        self.procs: dict[str, subprocess.Popen] = {}
        self.server: LocalBusServer | None = None
        self.killed: dict[str, int] = {}

    def start_server(self) -> str:
        """Start the local bus; its URL."""
        self.server = LocalBusServer()
        return self.server.url

    def stderr_path(self, name: str) -> Path:
        return self.out / f"{name}.stderr"

    def start_node(self, name: str, args: list[str], control: bool = False) -> None:
        """Start node ``name`` as ``python -m dctsim NODE_COMMAND args…``, its stderr to
        ``OUT/NAME.stderr``; ``control``: with pipes on its stdin and stdout (``--control``)."""
        self.start_command(name, [sys.executable, "-m", "dctsim", NODE_COMMAND[name], *args], control)

    def start_command(
        self, name: str, argv: list[str], control: bool = False, env: dict[str, str] | None = None
    ) -> None:
        """Start ``argv`` as node ``name`` (one of ours, or a user's ECU): its stderr to ``OUT/NAME.stderr``;
        it dies with this process (PR_SET_PDEATHSIG set before the command starts, so a program that knows
        nothing of dctsim dies with the run too)."""
        pipe = subprocess.PIPE if control else subprocess.DEVNULL
        with open(self.stderr_path(name), "w", encoding="utf-8") as stderr:
            try:
                self.procs[name] = subprocess.Popen(
                    argv,
                    stdin=pipe,
                    stdout=pipe,
                    stderr=stderr,
                    env=child_env(PYTHONUNBUFFERED="1", **(env or {})),
                    preexec_fn=death_signal_in_child,
                    process_group=0,  # a terminal's Ctrl-C reaches the run alone, which stops its nodes
                )
            except OSError as exc:
                raise RunError(f"cannot start {name} ({argv[0]}): {exc.strerror or exc}") from None

    def check_alive(self) -> None:
        """Raise RunError if the bus server or a node died (a node the scenario kills is recorded instead)."""
        if self.server is not None and not self.server.alive():
            raise RunError("the local bus server died")
        for name, proc in self.procs.items():
            rc = proc.poll()
            if rc is not None and name in self.expected_kills and name in self.live:
                self.killed[name] = rc  # the scenario's kill fault: carry on without it
                self.live = tuple(n for n in self.live if n != name)
                self.progress(f"node {name} killed as the scenario asks (exit code {rc})")
                continue
            if rc is not None and name not in self.killed:
                tail = last_line(self.stderr_path(name))
                what = "stopped before the run ended" if rc == 0 else "died"
                raise RunError(f"node {name} {what} (exit code {rc}){': ' + tail if tail else ''}")

    def any_running(self) -> bool:
        return any(p.poll() is None for p in self.procs.values())

    def wait_all(self, terminate: bool = False) -> list[str]:
        """Wait for every node to exit (terminate, then kill, one that does not); the errors to report.
        ``terminate``: the run was stopped before its end (a signal, a node never ready): every node still
        running is sent SIGTERM at once — it stops cleanly on it, or dies if it had not started — and that is
        no error of the node's."""
        errors: list[str] = []
        if terminate:
            for proc in self.procs.values():
                if proc.poll() is None:
                    proc.terminate()
            for name, proc in self.procs.items():
                try:
                    rc = proc.wait(10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    rc = proc.wait(5)
                    errors.append(f"node {name} did not stop on SIGTERM; killed")
                if rc not in (0, -signal.SIGTERM, -signal.SIGKILL) and name not in self.killed:
                    errors.append(self._exited(name, rc))
            return errors
        for name, proc in self.procs.items():
            if name in self.expected_kills and proc.poll() == -signal.SIGKILL:
                self.killed.setdefault(name, proc.returncode)
            try:
                rc = proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.terminate()
                try:
                    rc = proc.wait(5)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    rc = proc.wait(5)
                errors.append(f"node {name} did not stop on SIM_Control Stop; terminated")
            if rc not in (0, None) and name not in self.killed and not any(name in e for e in errors):
                errors.append(self._exited(name, rc))
        return errors

    def _exited(self, name: str, rc: int) -> str:
        """A node's exit with status ``rc``, with the last line it wrote to stderr."""
        tail = last_line(self.stderr_path(name))
        return f"node {name} exited with status {rc}{': ' + tail if tail else ''}"

    def stop_server(self) -> None:
        if self.server is not None:
            self.server.stop()
