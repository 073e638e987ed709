"""codegen: the loop's C — the simulation library, the embedded package, the firmware.

``write_package(out, loop, precision)`` writes the embedded package of a loop (loaded on
first use: :func:`workbench.codegen.package.write_package`).
"""

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach(__name__, submod_attrs={
    "package": ["write_package"]})
