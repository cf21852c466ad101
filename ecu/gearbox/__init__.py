"""The whole-gearbox configuration: the TCU's pre-selection layer over one synchroniser controller per rail
(``preselect``), its shift schedule (``schedule``), and the bus node ``TCU`` around it (``node``)."""
