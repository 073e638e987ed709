"""The paper's artefacts, recomputed and checked: Table 3 (:mod:`~workbench.paper.table3`),
Figs. 3-5 (:mod:`~workbench.paper.figures`, :mod:`~workbench.paper.frequency_study`), the
Table 2 inverse problem (:mod:`~workbench.paper.gain_fit` and its steps, ``fit_*``), the
values the paper leaves out (:mod:`~workbench.paper.omitted_values`), the delay-mismatch
split (:mod:`~workbench.paper.delay_mismatch`) and the published values they are compared
with (:mod:`~workbench.paper.published`).
"""
