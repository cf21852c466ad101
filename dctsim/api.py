"""The functions of the public API (``import dctsim``): what a user scripting dctsim needs."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path

from dctsim.ecu import load_calibration
from dctsim.ground.errors import UsageError
from dctsim.plant import load_params
from dctsim.scenarios.format import Scenario, Value, load_scenario
from dctsim.scenarios.results import EngagementResult, RunResult
from dctsim.scenarios.run import batch
from dctsim.scenarios.run.runner import Runner


def simulate(
    clutch: str = "wet",
    shift: str = "up",
    alignment: float = 0.25,
    strategy: str = "open-loop",
    *,
    params: str | Path | None = None,
    set: Mapping[str, Value] | None = None,
    calibration: str | Path | None = None,
    cal: Mapping[str, Value] | None = None,
    trace: bool = False,
) -> EngagementResult:
    """One engagement in batch (plant and TCU in this process, frames through the codec), as
    ``dctsim simulate``: an Engage request at t = 0, run until the TCU reports Engaged, Failed or 400 ms.

    ``clutch`` picks the embedded parameter set (or ``params`` a file); ``set`` overrides parameters
    (``{"hydraulics.supply_bar": 16}``), ``calibration`` / ``cal`` the TCU's. ``alignment`` is θ_H/δ in
    [0, 1); ``strategy`` one of ``open-loop``, ``sleeve-override``, ``excitation-trigger``. With ``trace``
    the result carries the plant's internal trace (SI columns)."""
    p = load_params(params, set, clutch=None if params else clutch)
    return batch.run_engagement(
        p, shift, alignment, strategy, load_calibration(calibration, cal), trace=trace
    )


def _scenario(scenario: str | Path | Scenario) -> Scenario:
    return scenario if isinstance(scenario, Scenario) else load_scenario(scenario)


def run_batch(scenario: str | Path | Scenario) -> list[EngagementResult]:
    """A single synchroniser's scenario (a file or a :class:`Scenario`) in batch: one result per Engage
    request of its sequence (a whole gearbox's: :func:`run` with ``clock="batch"``)."""
    results, _ = batch.run_sequence(_scenario(scenario))
    return results


def run(
    scenario: str | Path | Scenario,
    *,
    clock: str | None = None,
    bus: str | None = None,
    log: str | Path | None = None,
    out: str | Path | None = None,
    progress: Callable[[str], None] | None = None,
) -> RunResult:
    """A scenario of either configuration (the single synchroniser, or the whole gearbox with ``[gearbox]``)
    as ``dctsim run``: ``clock`` ``lockstep`` (deterministic) or ``realtime`` (default: the scenario's) with
    the bus, GBX, TCU and VEH as separate processes — ``bus`` ``local`` (start one) or any ``--bus`` value,
    the log and summaries in ``out`` (default ``dctsim-out/NAME``) — or ``batch``: the three nodes in this
    process, the same results, files only in ``out`` or ``log`` if given."""
    sc = _scenario(scenario)
    if clock == "batch":
        if bus is not None:
            raise UsageError("run(clock='batch', bus=…): a batch run has no bus")
        return batch.run(sc, log=log, out=out)
    return Runner(sc, clock=clock, bus=bus, log=log, out=out, progress=progress).run()
