"""Plants: the :class:`~workbench.models.plant.Plant` interface, the paper's quarter car
(Eq. 2) and its parameters, a first-order actuator in front of any plant, the registry.
"""
