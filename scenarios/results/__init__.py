"""What runs produce, in either configuration: each engagement's result (``engagement``; the whole
gearbox's rails: ``gearbox``), the node summaries and clock figures, the checks of a scenario's
expectations, a run's outcome and its RunResult, the plant trace file. Imported by every run, replay, study
and report."""

from dctsim.scenarios.results.checks import Check, check
from dctsim.scenarios.results.engagement import PHASE_KEYS, EngagementResult, engagement_results
from dctsim.scenarios.results.run import RunResult
from dctsim.scenarios.results.summaries import ClockFigures, NodeSummaries
from dctsim.scenarios.results.trace import write_trace, write_trace_csv

__all__ = [
    "PHASE_KEYS",
    "Check",
    "ClockFigures",
    "EngagementResult",
    "NodeSummaries",
    "RunResult",
    "check",
    "engagement_results",
    "write_trace",
    "write_trace_csv",
]
