"""Values published in Yao et al. (2019), labelled as the reference they are.

Nothing in the workbench computes with these except to compare against them.

Examples
--------
>>> TABLE3["bump"]["passive"]
0.7868
"""

from __future__ import annotations

__all__ = ["CITATION", "PAPER_CONTROLLERS", "PROPOSED", "TABLE3", "TABLE3_REDUCTIONS_PERCENT"]

CITATION = ("Yao J., Zhang M., Zhao Z., Li X., 'Adaptive control of a nonlinear suspension "
            "with time-delay compensation', Journal of Vibroengineering 21(3), 2019, "
            "doi:10.21595/jve.2019.20077")

#: The paper's three cases, as controller names, in the order of its figures: (c) passive,
#: (b) adaptive without and (a) with the delay compensation of Eq. 6.
PAPER_CONTROLLERS: tuple[str, ...] = ("passive", "adaptive-nocomp", "adaptive")
#: The controller the paper proposes, case (a): the benchmark's yardstick problem.
PROPOSED = "adaptive"

#: Table 3 of the paper: RMS sprung-mass acceleration [m/s²], by road and controller.
TABLE3: dict[str, dict[str, float]] = {
    "bump": {"passive": 0.7868, "adaptive": 0.0854, "adaptive-nocomp": 0.1688},
    "iso-c": {"passive": 1.1139, "adaptive": 0.3446, "adaptive-nocomp": 0.512},
}

#: Reductions against passive as the paper's text (Section 3.2) states them [%].
TABLE3_REDUCTIONS_PERCENT: dict[str, dict[str, float]] = {
    "bump": {"adaptive": 89.15, "adaptive-nocomp": 78.55},
    "iso-c": {"adaptive": 69.06, "adaptive-nocomp": 54.04},
}
