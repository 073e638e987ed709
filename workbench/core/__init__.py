"""What every layer shares and no layer above defines: validated parameters and settings
(:mod:`~workbench.core.params`), hostile-input parsing, the memory budget, the derived-artefact
cache, provenance, deprecation, interrupts and outputs written whole.
"""
