"""Standard JSON: no NaN or Infinity, numpy values as plain numbers."""

import json

import numpy as np

from workbench.core.json_output import dumps, standard


def test_non_finite_numbers_become_null_everywhere():
    document = {"a": float("nan"), "b": [1.0, float("inf"), -float("inf")],
                "c": {"d": np.float64("nan"), "e": np.array([1.0, np.inf])},
                "f": (np.int64(3), np.bool_(True)), "g": None, "h": "text"}
    text = dumps(document)
    assert json.loads(text) == {"a": None, "b": [1.0, None, None],
                                "c": {"d": None, "e": [1.0, None]}, "f": [3, True],
                                "g": None, "h": "text"}
    assert "NaN" not in text and "Infinity" not in text


def test_finite_values_are_unchanged():
    document = {"x": 0.1, "n": 2, "s": "θ", "l": [True, False]}
    assert standard(document) == document
    assert json.loads(dumps(document, indent=2)) == document
