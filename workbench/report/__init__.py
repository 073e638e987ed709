"""The verification report of ``workbench reproduce``: built whole or not at all
(:mod:`~workbench.report.build`), its notebooks executed (:mod:`~workbench.report.notebook_run`),
its pages (:mod:`~workbench.report.pages`) and sympy's syntax as text
(:mod:`~workbench.report.math_text`).
"""
