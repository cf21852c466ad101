"""What to run, and how: the rooms of dctsim above the plant, the ECU and the bus contract, in their order.

- :mod:`.format` — scenario files of both configurations: what to run (the lowest room)
- :mod:`.nodes` — the vehicles (VEH), fault injection, a scenario's three nodes assembled
- :mod:`.results` — what runs produce: engagement and rail results, node summaries, checks, the trace file
- :mod:`.transport` — buses: ``--bus`` parsing, the local bus server and its client, the lockstep hub
- :mod:`.process` — one node as a process: its clocks, its control pipes, its summary
- :mod:`.run` — a run: batch, and the bus session of node processes (supervisor, time master, bus log)
- :mod:`.rig` — ``dctsim.Rig``: a test drives the nodes tick by tick
- :mod:`.replay` — a recorded log played against live nodes, compared back to back
- :mod:`.studies` — Table 3 and sweeps (data only)
- :mod:`.reports` — figures and text made from results and studies
- :mod:`.cli` — the ``dctsim`` command, one module per command

Each room imports only rooms listed above it (``transport`` none of them) and ``dbc``, ``plant``, ``ecu``;
the layering is tested (``tests/test_architecture.py``).
"""
