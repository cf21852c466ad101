"""A run of a scenario: in batch (``batch``, on the one in-process lockstep loop of ``stepper``), or with its
nodes as processes on a bus — the bus session (``session``: the supervised processes of ``supervisor``, the
time master of ``timemaster``, the bus log of ``buslog``), the run itself (``runner``), what it leaves
(``outputs``), the gaps real time watches (``gaps``) and the frame source a replay plays (``source``)."""

from dctsim.scenarios.results.run import RunResult
from dctsim.scenarios.run.runner import FrameSource, Runner, run
from dctsim.scenarios.run.supervisor import LocalBusServer

__all__ = ["FrameSource", "LocalBusServer", "RunResult", "Runner", "run"]
