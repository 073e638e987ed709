"""What a sweep's local worker process does first (a dask worker preload).

The worker processes of the python backend's local cluster share the terminal's process
group, so Ctrl-C reaches them too, and each would print a ``KeyboardInterrupt``
traceback. They ignore SIGINT instead: the sweep's own process receives it, keeps the
finished chunks and closes the cluster, which stops them. Nor do they log: what goes
wrong in a run reaches the sweep's process as the task's exception, and what distributed
logs as a worker goes down (a comm cut by the closing, with a traceback) is noise after
the command's one line.
"""

from __future__ import annotations

import logging
import signal

__all__ = ["dask_setup"]


def dask_setup(worker) -> None:
    """Called by dask in the worker process before it runs a task."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    logging.getLogger("distributed").setLevel(logging.CRITICAL)
