"""What the nodes of a run report: each node's summary record, and the clock figures the node runner adds.

The records are TypedDicts because they are JSON: a node process writes its summary to ``NODE.json`` and
the runner reads it back; in batch the same records come straight from the node objects. The gearbox's and
the TCU's record types live beside the nodes that make them (``plant.node``, ``ecu.node``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TypedDict, cast

from dctsim.ecu.gearbox.node import GearboxTcuSummary
from dctsim.ecu.single.node import SynchroniserTcuSummary
from dctsim.plant.gearbox.node import GearboxPlantSummary
from dctsim.plant.single.node import SynchroniserPlantSummary
from dctsim.scenarios.nodes.requester import ShiftRequesterSummary
from dctsim.scenarios.nodes.vehicle import DriveVehicleSummary

#: each node's summary record, in either configuration
PlantSummary = SynchroniserPlantSummary | GearboxPlantSummary
TcuSummary = SynchroniserTcuSummary | GearboxTcuSummary
VehicleSummary = ShiftRequesterSummary | DriveVehicleSummary


#: the lateness histogram's range, ms: a percentile beyond it is only known to be at least this
LATENESS_RANGE_MS = 1000.0


def lateness_text(fig: ClockFigures) -> str:
    """``p50 … / p99 … / max … ms`` of a node's clock figures; a percentile beyond the histogram's range
    is said as ``> 1 s`` (it is known only to be at least that; the maximum is exact)."""

    def pct(value: float) -> str:
        return "> 1 s" if value >= LATENESS_RANGE_MS else f"{value:.3f}"

    return (
        f"p50 {pct(fig['lateness_p50_ms'])} / p99 {pct(fig['lateness_p99_ms'])} / "
        f"max {fig['lateness_max_ms']:.3f} ms"
    )


class ClockFigures(TypedDict, total=False):
    """What a node measured of its own clock (lateness in ms) and what it sent; the runner adds what of that
    reached its log. ``error`` replaces the figures when the node's clock failed."""

    clock: str
    ticks: int
    overruns: int
    frames_sent: dict[str, int]
    frames_rejected: dict[str, dict[str, int]]  # message (or "other") → reason → frames refused
    start_wall_s: float  # real time: wall-clock time of the node's t = 0 (s since the epoch)
    lateness_p50_ms: float  # a percentile beyond the histogram's range is given as LATENESS_RANGE_MS
    lateness_p99_ms: float
    lateness_max_ms: float  # exact
    error: str | None
    frames_logged: int
    frames_missing: int
    frames_foreign: int  # frames logged on the node's IDs beyond those it sent (another sender)


@dataclass
class NodeSummaries:
    """The summaries of one run's nodes; a node that was killed, or is played from a recording, has none."""

    gbx: PlantSummary | None = None
    tcu: TcuSummary | None = None
    veh: VehicleSummary | None = None

    def present(self) -> dict[str, dict]:
        """The summaries there are, by node name."""
        return {
            name: dict(s)
            for name, s in (("GBX", self.gbx), ("TCU", self.tcu), ("VEH", self.veh))
            if s is not None
        }

    def notes(self) -> list[str]:
        """What the nodes saw that a user should know beside the verdict: commands the gearbox refused."""
        refused = cast(dict, self.gbx).get("tool_switch_ins_refused", 0) if self.gbx is not None else 0
        if not refused:
            return []
        return [
            f"GBX refused {refused} excitation-tool switch-in{'s' if refused != 1 else ''}: the tool steps "
            "in once per engagement, and TCU_SyncCmd switched it in again before the sleeve was back"
        ]

    def clock(self, name: str) -> ClockFigures:
        """A node's clock figures (empty if it has no summary)."""
        summary = {"GBX": self.gbx, "TCU": self.tcu, "VEH": self.veh}[name]
        return cast(ClockFigures, summary.get("clock", {})) if summary is not None else {}

    @classmethod
    def read(cls, folder: Path, names: tuple[str, ...]) -> NodeSummaries:
        """The summaries the node processes wrote (``NAME.json`` in ``folder``) for those of ``names`` that
        did."""
        found: dict[str, dict] = {}
        for name in names:
            path = Path(folder) / f"{name}.json"
            if path.exists():
                found[name] = json.loads(path.read_text(encoding="utf-8"))
        return cls(
            gbx=cast(PlantSummary, found["GBX"]) if "GBX" in found else None,
            tcu=cast(TcuSummary, found["TCU"]) if "TCU" in found else None,
            veh=cast(VehicleSummary, found["VEH"]) if "VEH" in found else None,
        )
