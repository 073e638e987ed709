"""The examples in the docstrings run and print what they say."""

import doctest
import importlib
import pkgutil

import pytest

import workbench

#: Modules that must carry at least one example.
WITH_EXAMPLES = ["core.params", "core.deprecation", "models.quarter_car", "models.plant",
                 "models.actuator_lag", "models.registry", "models.quarter_car_declaration",
                 "controllers.controller", "controllers.backstepping", "controllers.skyhook",
                 "controllers.lqr", "controllers.registry", "closed_loop", "codegen.lowering",
                 "codegen.casadi_loop", "sim.delay_line", "roads.profiles", "roads.catalog",
                 "sim.simulation", "sim.metrics", "paper.published", "paper.omitted_values",
                 "explore.scenarios", "", "lti.loop_analysis", "codegen.package_prefix",
                 "codegen.vector_files", "codegen.firmware_build", "sim.sil_reference"]
#: Every module of the package (examples anywhere are run).
ALL = ["", *sorted(m.name.removeprefix("workbench.") for m in
                  pkgutil.walk_packages(workbench.__path__, "workbench.")
                  if not m.name.startswith("workbench.notebooks"))]


@pytest.mark.parametrize("name", ALL)
def test_docstring_examples(name):
    module = importlib.import_module(f"workbench.{name}".rstrip("."))  # "": the package
    failures, tried = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    if name in WITH_EXAMPLES:
        assert tried > 0, f"workbench.{name} has no example"
    assert failures == 0


def test_the_modules_that_need_examples_exist():
    # A moved module left behind here would silently stop being checked.
    assert set(WITH_EXAMPLES) <= set(ALL)
