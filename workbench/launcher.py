"""The ``workbench`` console script: thread settings, then :func:`workbench.cli.main`.

One BLAS/OpenMP thread unless the user set one (``OPENBLAS_NUM_THREADS`` …): the matrices
of this workbench are small (n ≲ 50), and a BLAS pool only contends with the sweeps' own
workers (measured: eigenvalue solves up to 100× slower on a loaded 2-core machine). It must
be set before numpy is imported, hence this module, which imports nothing else first.
"""

from __future__ import annotations

import os
import sys

__all__ = ["main"]

_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def main() -> int:
    """Entry point of the console script (exit status as :func:`workbench.cli.main`)."""
    for name in _THREAD_VARIABLES:
        os.environ.setdefault(name, "1")
    from workbench.cli import main as cli_main
    return cli_main(sys.argv[1:])


def run() -> None:
    """The console script: :func:`main`, then the process's end
    (:func:`workbench.cli.process_exit.exit_process`)."""
    status = main()
    from workbench.cli.process_exit import exit_process
    exit_process(status)


if __name__ == "__main__":
    run()
