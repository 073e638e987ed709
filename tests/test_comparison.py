import json

import pytest

from workbench.paper.published import TABLE3, TABLE3_REDUCTIONS_PERCENT
from workbench.paper.table3 import Table3, Table3Cell, compute_table3


def _table(values):
    cells = [Table3Cell(road, c, TABLE3[road][c], values[road][c])
             for road in ("bump", "iso-c") for c in ("passive", "adaptive", "adaptive-nocomp")]
    return Table3(cells, {})


def test_paper_reductions_follow_from_paper_table():
    # The paper's text and its Table 3 agree with each other.
    for road, rows in TABLE3_REDUCTIONS_PERCENT.items():
        for controller, percent in rows.items():
            p, c = TABLE3[road]["passive"], TABLE3[road][controller]
            assert 100 * (p - c) / p == pytest.approx(percent, abs=0.01)


def test_paper_values_reproduce_paper_reductions():
    table = _table(TABLE3)
    for row in table.reductions():
        assert row["workbench_percent"] == pytest.approx(row["paper_percent"], abs=0.01)
    assert all("holds" in f for f in table.findings())


def test_broken_ordering_is_said_plainly():
    values = {"bump": {"passive": 1.0, "adaptive": 0.5, "adaptive-nocomp": 0.4},
              "iso-c": {"passive": 1.0, "adaptive": 1.2, "adaptive-nocomp": 1.1}}
    findings = _table(values).findings()
    assert "does NOT hold" in findings[0] and "is not below without" in findings[0]
    assert "is not below passive" in findings[1]
    diverged = {"bump": {"passive": 1.0, "adaptive": None, "adaptive-nocomp": 0.4},
                "iso-c": values["iso-c"]}
    assert "diverged" in _table(diverged).findings()[0]
    assert _table(diverged).cell("bump", "adaptive").gap_percent is None


@pytest.mark.slow
def test_table3_at_defaults():
    table = compute_table3()
    passive = table.cell("bump", "passive")
    assert passive.workbench == pytest.approx(0.7868, rel=0.01)
    assert abs(passive.gap_percent) < 1.0
    data = json.loads(table.to_json())
    assert len(data["cells"]) == 6 and len(data["reductions"]) == 4
    assert table.to_csv().splitlines()[0].startswith("road,controller,paper")
    md = table.to_markdown()
    assert "| Passive | Bump road | 0.7868 |" in md
    # The paper's ordering, as computed at the default (stand-in) gains; a change that
    # breaks it must be reported by findings(), and this test then says which road.
    for road in ("bump", "iso-c"):
        a, b, p = (table.cell(road, c).workbench
                   for c in ("adaptive", "adaptive-nocomp", "passive"))
        assert a < b < p, road
