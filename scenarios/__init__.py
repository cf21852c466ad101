"""What to run, and how: the rooms of dctsim above the plant, the ECU and the bus contract.

- :mod:`.format` — scenario files: what to run (the lowest room)
- :mod:`.nodes` — the requester (VEH), fault injection, a scenario's three nodes assembled
- :mod:`.results` — what runs produce: engagement results, node summaries, checks, the trace file
- :mod:`.wirings` — batch, and node processes on a bus: supervisor, time master, bus log, transport
- :mod:`.replay` — a recorded log played against live nodes, compared back to back
- :mod:`.studies` — Table 3 and sweeps (data only)
- :mod:`.reports` — figures and text made from results and studies
- :mod:`.cli` — the ``dctsim`` command, one module per command

Each room imports only the rooms listed above it (and ``dbc``, ``plant``, ``ecu``); the layering is tested.
"""
