"""The one exception hierarchy of dctsim: every error it raises on purpose is a :class:`DctsimError`.

- :class:`UserError` — something the user gave cannot be used (a file, an option, a value); the message is
  one line naming it. The command line prints it and exits with status 2, having written nothing.
- :class:`RunFailure` — a run was started and could not complete (a node died, the bus was lost, the plant
  left its physical range). The command line prints it and exits with status 1.

Each package defines its own classes under these two (``ParamError``, ``CalibrationError``, ``DbcError``,
``ScenarioError``, ``BusError``, ``ReplayError``, ``SweepError``; ``PlantDiverged``, ``NodeError``,
``RunError``), and keeps the built-in base it always had (``ValueError``, ``RuntimeError``), so callers that
caught those still do. This module imports nothing: every package may use it.
"""

from __future__ import annotations


class DctsimError(Exception):
    """Root of every error dctsim raises on purpose."""


class UserError(DctsimError):
    """Bad input: a file, an option or a value that cannot be used (command line: one line, exit 2)."""


class RunFailure(DctsimError):
    """A run that could not complete (command line: one line, exit 1)."""
