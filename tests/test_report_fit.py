"""The report's Table 3 section shows the calibrated column (review 13, finding 7): the
shipped ``calibrate`` result's best point beside the stand-ins, labelled as a fit and not
as the paper's parameters, with the result's provenance (and a warning when stale)."""

import copy
import re

from workbench.paper import gain_fit
from workbench.report import pages

#: Table3.to_dict()'s cells, as the report gets them (values: made up).
DOC = {"cells": [
    {"road": "bump", "controller": "passive", "paper": 0.7868, "workbench": 0.7888,
     "gap_percent": 0.254},
    {"road": "bump", "controller": "adaptive", "paper": 0.0854, "workbench": 0.1765,
     "gap_percent": 106.7},
    {"road": "bump", "controller": "adaptive-nocomp", "paper": 0.1688, "workbench": 0.2095,
     "gap_percent": 24.1},
    {"road": "iso-c", "controller": "adaptive", "paper": 0.3446, "workbench": 0.6486,
     "gap_percent": 88.2},
    {"road": "iso-c", "controller": "adaptive-nocomp", "paper": 0.512, "workbench": 0.7677,
     "gap_percent": 49.9}]}


def _rows(text):
    return [re.findall(r"<td[^>]*>(.*?)</td>", row) for row in
            re.findall(r"<tr>(.*?)</tr>", text.split("<tbody>")[1].split("</tbody>")[0])]


def test_table3_shows_the_shipped_fit_beside_the_stand_ins():
    fit = pages.shipped_fit()
    assert fit is not None and fit["best"]["table3"]
    text = pages.table3_html(DOC)
    head = re.findall(r"<th>(.*?)</th>", text)
    stand_ins = next(i for i, h in enumerate(head) if "stand-ins" in h)
    fitted = next(i for i, h in enumerate(head) if "fit (not the paper&#x27;s parameters)" in h)
    assert fitted == stand_ins + 2  # beside the stand-ins (after their gap)
    for row, cell in zip(_rows(text), DOC["cells"], strict=True):
        key = f"{cell['controller']}/{cell['road']}"
        if key in gain_fit.CELLS:
            assert row[fitted] == f"{fit['best']['table3'][key]:.4g}"
            assert row[fitted + 1] == f"{round(fit['best']['gaps'][key], 1):.4g}"
        else:  # passive does not depend on the controller's parameters
            assert row[fitted] == "—"
    # Its provenance, under the table.
    prov = fit["provenance"]
    assert "not the paper&#x27;s parameters" in text and "workbench calibrate" in text
    assert prov["date"] in text
    if "source_hash" in prov:
        assert prov["source_hash"][:12] in text


def test_the_fit_note_warns_when_the_result_is_stale():
    fit = copy.deepcopy(pages.shipped_fit())
    fit["provenance"]["source_hash"] = gain_fit.source_hash()
    assert "STALE" not in pages.table3_html(DOC, fit)
    fit["provenance"]["source_hash"] = "0" * 64
    assert ">STALE</span>" in pages.table3_html(DOC, fit)


def test_no_fit_no_column():
    text = pages.table3_html(DOC, fit=False)
    assert "fit (not" not in text and "calibrate" not in text
