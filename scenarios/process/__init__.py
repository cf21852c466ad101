"""One node as a process: ``dctsim plant|ecu|veh`` opens the bus and runs the node's clock (``clock``:
lockstep on SIM_Tick, or real time against absolute deadlines, with its figures in ``clockstats``), the
garbage collector where a real-time period has slack (``garbage``), a rig's control pipes (``control``), and
the node's summary and trace written at its stop (``serve``)."""
