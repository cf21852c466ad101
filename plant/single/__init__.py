"""The single-synchroniser configuration: the paper's synchroniser as the bus node ``GBX``
(:class:`~dctsim.plant.single.node.SynchroniserPlantNode`) and its side of the bus contract (``io``)."""
