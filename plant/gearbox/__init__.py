"""The whole-gearbox configuration: the 7-speed dual clutch transmission with reverse — four double-sided
synchronisers on two input shafts (``model``), each gear's synchroniser parameters (``gears``), and the
gearbox as the bus node ``GBX`` (``node``)."""
