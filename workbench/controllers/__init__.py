"""Controllers: sampled-data laws, the paper's and the baselines, and plug-ins."""

from workbench.controllers.registry import CONTROLLERS, Controller, get_controller

__all__ = ["CONTROLLERS", "Controller", "get_controller"]
