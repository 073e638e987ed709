"""The road inputs ``q(t)``: the bump of Eq. 20 and ISO 8608 random roads
(:mod:`~workbench.roads.profiles`), their names and defaults without numpy
(:mod:`~workbench.roads.catalog`).
"""
