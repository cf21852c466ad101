"""``dctsim.Rig``: a test drives the nodes tick by tick (``rig``), in process or as processes over a bus
(``engines``; ``here``: the gearbox in the test's process, the TCU over the bus), what it keeps of its bus
(``history``), what it gives a test (``records``), and its diagnostic tester (``diag``)."""
