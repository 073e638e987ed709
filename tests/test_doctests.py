"""The examples in the docstrings run and print what they say."""

import doctest
import importlib

import pytest

MODULES = ["params", "model", "lowering", "controllers", "roads", "simulation", "metrics",
           "paper", "calibration"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(f"workbench.{name}")
    failures, tried = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert tried > 0, f"workbench.{name} has no example"
    assert failures == 0
