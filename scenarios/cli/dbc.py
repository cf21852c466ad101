"""``dctsim dbc``: the bus contract in plain words — each message's ID, length, cycle time, sender, E2E
protection and share of the bus, and the total load."""

from __future__ import annotations

import argparse
import json
from typing import Any

from dctsim.dbc import Codec
from dctsim.dbc.busload import CONFIGURATIONS, configuration


def add(sub: Any) -> None:
    d = sub.add_parser("dbc", help="the DBC's messages, cycle times, E2E and bus load (dctsim --dbc F dbc)")
    d.add_argument("--json", action="store_true", help="one JSON object (fractions of the bit rate)")
    d.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    codec = Codec()
    loads = {config: codec.bus_load(config) for config in CONFIGURATIONS}
    load = {"bitrate": loads["single"]["bitrate"], "messages": {}}
    for each in loads.values():
        load["messages"].update(each["messages"])
    rows = []
    for msg in sorted(codec.db.messages, key=lambda m: m.frame_id):
        rows.append(
            {
                "name": msg.name,
                "id": msg.frame_id,
                "bytes": msg.length,
                "cycle_ms": msg.cycle_time,
                "sender": codec.sender(msg.name),
                "e2e_data_id": codec.data_id(msg.name),
                "configuration": configuration(msg),
                "load": round(load["messages"][msg.name], 9) if msg.name in load["messages"] else None,
            }
        )
    if args.json:
        print(
            json.dumps(
                {
                    "dbc": str(codec.path),
                    "bitrate": load["bitrate"],
                    "total_load": round(loads["single"]["total"], 9),
                    "total_load_gearbox": round(loads["gearbox"]["total"], 9),
                    "messages": rows,
                },
                indent=2,
            )
        )
        return 0
    print(f"{codec.path}: {len(rows)} messages, {load['bitrate'] // 1000} kbit/s")
    print(
        f"  {'ID':>5s}  {'message':20s} {'bytes':>5s} {'cycle':>7s}  {'sender':6s} {'E2E':10s} {'load':>7s}"
        "  bus"
    )
    for r in rows:
        cycle = f"{r['cycle_ms']} ms" if r["cycle_ms"] else "event"
        e2e = f"ID {r['e2e_data_id']}" if r["e2e_data_id"] else "—"
        share = f"{r['load'] * 100:6.2f} %" if r["load"] is not None else "      —"
        name, sender = r["name"], r["sender"]
        print(
            f"  0x{r['id']:03X}  {name:20s} {r['bytes']:5d} {cycle:>7s}  {sender:6s} {e2e:10s} {share}"
            f"  {r['configuration']}"
        )
    single, whole = loads["single"]["total"] * 100, loads["gearbox"]["total"] * 100
    print(
        "  bus load of the cyclic messages (worst-case bit stuffing): "
        f"{single:.1f} % single synchroniser, {whole:.1f} % whole gearbox"
    )
    return 0
