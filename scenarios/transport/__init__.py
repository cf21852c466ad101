"""The transport: opening a bus from one ``--bus`` value (``bus``), where dctsim may talk (``address``), the
local bus server for python-can-remote's protocol (``localbus``) and its client, the ``dctsim`` python-can
interface (``remote``), their WebSocket framing (``wsframe``), and the lockstep hub a rig's own nodes share
(``hub``). It knows nothing of nodes, scenarios or runs: only frames."""
