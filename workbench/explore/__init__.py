"""Engines that run many loops of any plant and controller: sweeps on dask into xarray
(:mod:`~workbench.explore.sweep`), the comparison of controllers
(:mod:`~workbench.explore.compare`), the baselines' search
(:mod:`~workbench.explore.baselines`), robustness over loads
(:mod:`~workbench.explore.robustness`), the standard scenarios
(:mod:`~workbench.explore.scenarios`) and result files (:mod:`~workbench.explore.exports`).
"""
