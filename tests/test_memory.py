"""The memory budget: sizes parsed, work refused before it starts."""

import pytest

from workbench.core import memory
from workbench.core.memory import BUDGET_ENV, budget, parse_size, require_fits


@pytest.mark.parametrize("text, value", [("1e9", 1e9), ("512M", 512 * 2**20),
                                         ("1.5G", 1.5 * 2**30), ("2gb", 2 * 2**30),
                                         ("4096K", 4096 * 1024)])
def test_sizes(text, value):
    assert parse_size(text) == value


@pytest.mark.parametrize("text", ["", "G", "-1G", "nan", "infG", "1X", "0"])
def test_bad_sizes_name_the_variable(text):
    with pytest.raises(ValueError, match=BUDGET_ENV):
        parse_size(text)


def test_budget_is_half_the_available_memory_or_the_override(monkeypatch):
    monkeypatch.delenv(BUDGET_ENV, raising=False)
    monkeypatch.setattr(memory, "available_memory", lambda: 8e9)
    assert budget() == 4e9
    monkeypatch.setenv(BUDGET_ENV, "1G")
    assert budget() == 2**30
    with pytest.raises(ValueError, match=r"^duration/dt: a run of 10 steps needs about 2 GiB"):
        require_fits(2 * 2**30, "duration/dt", "a run of 10 steps")
    require_fits(2**29, "duration/dt", "a run of 10 steps")


def test_available_memory_is_positive():
    assert memory.available_memory() > 0


def test_a_simulation_is_refused_before_it_allocates(monkeypatch):
    from workbench.core.params import SimulationSettings
    from workbench.sim.simulation import simulate
    monkeypatch.setenv(BUDGET_ENV, "10M")
    with pytest.raises(ValueError, match=r"^duration/dt: a run of 50000 RK4 steps"):
        simulate("passive", "bump", settings=SimulationSettings())
