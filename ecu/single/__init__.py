"""The single-synchroniser configuration: the TCU of the paper's synchroniser (``tcu``: monitoring,
controller, strategy, tasks) and the bus node ``TCU`` around it (``node``)."""
