"""Shared fixtures and helper roads for the tests."""

from __future__ import annotations

import functools
import math
import os
import shutil
import zlib
from dataclasses import dataclass, field

import matplotlib
import numpy as np
import pytest

from workbench.roads.profiles import Road

matplotlib.use("Agg")

#: Skips a test (or, as ``pytestmark``, a module) on a machine without a C compiler.
needs_compiler = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                                    reason="no C compiler")



def needs_tools(missing: bool, reason: str, required: bool | None = None):
    """A test's decorator: skip when a tool is ``missing`` — or, where the firmware tests
    are required (``WB_REQUIRE_FIRMWARE=1``, exported by ``.ci/run`` where it has or could
    install the toolchain), fail: a CI whose toolchain install failed must not pass by
    skipping them."""
    if required is None:
        required = os.environ.get("WB_REQUIRE_FIRMWARE") == "1"
    if not missing:
        return lambda test: test
    if not required:
        return pytest.mark.skip(reason=reason)

    def decorate(test):
        @functools.wraps(test)
        def failing(*args, **kwargs):
            pytest.fail(f"WB_REQUIRE_FIRMWARE=1, but {reason}")
        return failing
    return decorate


@dataclass(frozen=True)
class SineRoad(Road):
    """q = amplitude·sin(ω t), smooth, for closed-form comparisons."""

    amplitude: float = 0.01
    omega: float = 10.0
    name: str = field(default="sine", init=False)
    transient: bool = field(default=False, init=False)

    def evaluate(self, t, side="right"):
        t = np.asarray(t, dtype=float)
        return (self.amplitude * np.sin(self.omega * t),
                self.amplitude * self.omega * np.cos(self.omega * t))


@dataclass(frozen=True)
class ZeroRoad(Road):
    """q ≡ 0."""

    name: str = field(default="zero", init=False)

    def evaluate(self, t, side="right"):
        t = np.asarray(t, dtype=float)
        return np.zeros_like(t), np.zeros_like(t)


@pytest.fixture
def rng(request):
    """A random generator of this test's own, seeded from its name: reproducible, and
    independent of which other tests ran before it."""
    return np.random.default_rng([20190321, zlib.crc32(request.node.nodeid.encode())])


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    import matplotlib.pyplot as plt
    plt.close("all")


def relative_error(a, b) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), math.ulp(1.0)))
