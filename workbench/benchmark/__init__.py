"""``workbench bench``: the compiled kernels against independent implementations
(:mod:`~workbench.benchmark.kernels`) and whole commands against the interpreter's floor
(:mod:`~workbench.benchmark.startup`).
"""
