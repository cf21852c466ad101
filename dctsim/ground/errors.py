"""Every error class of dctsim, in one tree: every error it raises on purpose is a :class:`DctsimError`.

- :class:`UserError` — something the user gave cannot be used (a file, an option, a value); the message is
  one line naming it. The command line prints it and exits with status 2, having written nothing.
- :class:`RunFailure` — a run was started and could not complete (a node died, the bus was lost, the plant
  left its physical range). The command line prints it and exits with status 1.

Each class keeps the built-in base it always had (``ValueError``, ``RuntimeError``, ``AssertionError``), so
callers that caught those still do. The packages raise these classes and re-export the ones their users
catch (``dctsim.plant.ParamError`` …). This module imports nothing: every package may use it.
"""

from __future__ import annotations


class DctsimError(Exception):
    """Root of every error dctsim raises on purpose."""


class UserError(DctsimError):
    """Bad input: a file, an option or a value that cannot be used (command line: one line, exit 2)."""


class RunFailure(DctsimError):
    """A run that could not complete (command line: one line, exit 1)."""


# -- bad input -------------------------------------------------------------------------------------------
class DbcError(UserError, ValueError):
    """A DBC file that cannot be used, or a frame/signal that does not fit it."""


class ParamError(UserError, ValueError):
    """A parameter file or override that cannot be used; the message names the file and key."""


class CalibrationError(UserError, ValueError):
    """A calibration file or value that cannot be used; the message names the file and key."""


class ScenarioError(UserError, ValueError):
    """A scenario file that cannot be used; the message names the file and field."""


class SweepError(UserError, ValueError):
    """A sweep file or option that cannot be used; one line naming the file and field."""


class ReplayError(UserError, ValueError):
    """A log, option or recording that cannot be replayed; one line naming the file, frame or option."""


class BusError(UserError, ValueError):
    """A --bus value that cannot be parsed or opened (message names the value)."""


class OutputError(UserError, RuntimeError):
    """An output folder or file a run cannot use: not writable, a link, or held by another run."""


class OutputInUse(OutputError):
    """An output folder another run holds."""


class LogFormatError(UserError, ValueError):
    """A bus log this installation cannot write."""


class TraceFormatError(UserError, ValueError):
    """A trace file this installation cannot write."""


class StrategyError(UserError, ValueError):
    """A synchroniser strategy the TCU does not have."""


class UsageError(UserError):
    """A mistake in what the user asked for on the command line: reported in one line, exit status 2."""


class RigError(UserError, ValueError):
    """A message, signal or choice the DBC does not have, or an option the rig does not take."""


class RigSetupError(RigError):
    """The rig cannot be set up as asked (an ECU that does not start or does not answer, a bad option)."""


# -- a run that could not complete -----------------------------------------------------------------------
class RunError(RunFailure, RuntimeError):
    """The run could not complete (a node died, a node or the bus did not answer); one line, names the
    node."""


class RigInvalid(RunFailure, RuntimeError):
    """A real-time rig whose host could not keep real time (frames its timeouts watch fell silent beyond
    them): what the ECU did then is not the ECU's, the test is neither passed nor failed but invalid."""


class NodeError(RunFailure, RuntimeError):
    """A node cannot go on (bus closed, clock master gone); the message says why in one line."""


class LayoutError(RuntimeError):
    """A definition of the package that contradicts another (found at import, never by a user's input):
    the installation itself is broken."""


class PlantDiverged(RunFailure, RuntimeError):
    """The state left its physical range: the run cannot go on (the message says when and what)."""


class SweepLost(RunFailure, RuntimeError):
    """A sweep whose executor went away (the Dask scheduler lost, the local pool broken): rows are kept."""


class OutputLost(RunFailure, RuntimeError):
    """A result the run could not write whole (a full disk, a file size limit): no verdict stands on it."""


class NvmError(RunFailure, ValueError):
    """An NVM file the TCU cannot read or keep: reported in its summary; the TCU goes on from memory."""


class NvmPathError(UserError, ValueError):
    """An NVM path that is no NVM file (a FIFO, a device, a link, a folder, too big): no TCU starts."""


class DiagDataError(UserError, ValueError):
    """A diagnostic value that does not fit its data identifier (its length, its range)."""


class DiagError(RunFailure, RuntimeError):
    """A diagnostic exchange that failed: no response, a negative response, a transport error."""


class WaitTimeout(DctsimError, AssertionError):
    """:meth:`dctsim.Rig.wait_for` did not see what it waited for; the message shows the signal's last
    values. An ``AssertionError`` too, so pytest reports it as a failed expectation."""


# -- a frame refused ------------------------------------------------------------------------------------
#: why a receiver refuses a frame (:meth:`dctsim.dbc.Codec.accept`); each is counted, none is acted on
REJECT_REASONS = ("error", "remote", "fd", "extended", "short", "value")


class FrameRejected(DctsimError, ValueError):
    """A received frame that a node must not act on; ``reason`` is one of :data:`REJECT_REASONS`.

    Neither a :class:`UserError` nor a :class:`RunFailure`: what another node sends never ends a command,
    it is counted."""

    def __init__(self, reason: str, detail: str):
        super().__init__(detail)
        self.reason = reason
