"""The plot of a drive sequence, from its bus log: each rail's travel, the shaft speeds, the gears (the one
carrying the engine, the one pre-selected) and each rail's solenoids."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import can

from dctsim.dbc import Codec
from dctsim.dbc.layout import COMMAND_SIGNALS, POSITION_SIGNAL, RAIL_SIGNALS
from dctsim.scenarios.reports.plots import plt, save


def _series(log: Path, codec: Codec) -> dict[str, list[tuple[float, dict[str, Any]]]]:
    wanted = ("GBX_RailPositions", "GBX_ShaftSpeeds", "VEH_GearboxDrive", "TCU_GearboxStatus", "TCU_RailCmd")
    ids = {codec.frame_id(name): name for name in wanted}
    out: dict[str, list[tuple[float, dict[str, Any]]]] = {name: [] for name in wanted}
    for msg in can.LogReader(str(log)):
        name = ids.get(msg.arbitration_id)
        if name is None:
            continue
        decoded = codec.decode(msg.arbitration_id, bytes(msg.data))
        if decoded is not None:
            out[name].append((msg.timestamp, decoded.signals))
    return out


def plot_drive(log: Path, path: Path, title: str | None = None) -> Path:
    codec = Codec()
    s = _series(log, codec)
    fig, axes = plt.subplots(4, 1, figsize=(10, 9), sharex=True)
    travel, speeds, gears, valves = axes
    for rail, name in POSITION_SIGNAL.items():
        points = s["GBX_RailPositions"]
        travel.plot([t for t, _ in points], [v[name] for _, v in points], label=f"rail {rail}")
    travel.set_ylabel("sleeve travel, mm\n(+ towards the higher gear)")
    travel.legend(loc="upper right", ncol=4, fontsize=8)
    for signal, label in (
        ("OddShaftSpeed", "odd input"),
        ("EvenShaftSpeed", "even input"),
        ("OutputShaftSpeed", "output"),
    ):
        points = s["GBX_ShaftSpeeds"]
        speeds.plot([t for t, _ in points], [v[signal] for _, v in points], label=label)
    speeds.set_ylabel("speed, rpm")
    speeds.legend(loc="upper right", fontsize=8)
    drive = s["VEH_GearboxDrive"]
    status = s["TCU_GearboxStatus"]
    gears.step(
        [t for t, _ in drive], [v["DrivingGear"] for _, v in drive], where="post", label="carrying the engine"
    )
    gears.step(
        [t for t, _ in status],
        [v["TargetGear"] for _, v in status],
        where="post",
        ls="--",
        label="pre-selection target",
    )
    gears.set_ylabel("gear (8 = R)")
    gears.legend(loc="upper right", fontsize=8)
    commands = s["TCU_RailCmd"]
    for k, (low, high) in enumerate(COMMAND_SIGNALS.values()):
        t = [c for c, _ in commands]
        level = [2 * k + (v[high] - v[low]) * 0.4 for _, v in commands]
        valves.step(t, level, where="post", lw=0.8)
    ticks = [f"{rail} ({minus}↓ {plus}↑)" for rail, (_, minus, plus) in RAIL_SIGNALS.items()]
    valves.set_yticks([0, 2, 4, 6], ticks)
    valves.set_ylabel("solenoids")
    valves.set_xlabel("time, s")
    if title is not None:
        fig.suptitle(title)
    return save(fig, path, rect=(0, 0, 1, 0.97))
