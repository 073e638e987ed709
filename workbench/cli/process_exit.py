"""How the ``workbench`` process ends: :func:`exit_process`.

An interrupted command may leave daemon threads blocked in C — an interrupted report's
notebook workers, in zmq's clean-up of a killed kernel, which the report does not wait for
(:data:`workbench.report.notebook_run.STOP_GRACE`). Such a thread that wakes while the
interpreter finalizes aborts the process ("Fatal Python error: PyThreadState_Get: the
function must be called with the GIL held … finalizing", status -6, seen in CI on a
loaded machine) after the command's one ``error: interrupted`` line. After an interrupt
with daemon threads still alive the process therefore ends without finalizing
(``os._exit``, the streams flushed first): everything of the command's own was cleaned up
by then (its ``finally`` blocks: the output's sibling directory, the kernels' files), and
the threads hold nothing of ours.
"""

from __future__ import annotations

import os
import sys
import threading

__all__ = ["exit_process"]

#: The exit statuses of an interrupt (SIGINT, SIGTERM).
_INTERRUPTED = (128 + 2, 128 + 15)


def exit_process(status: int):
    """End the process with ``status`` (see the module docstring)."""
    left = [t for t in threading.enumerate()
            if t.daemon and t.is_alive() and t is not threading.main_thread()]
    if status in _INTERRUPTED and left:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):  # a reader gone, a stream closed: nothing to add
                pass
        os._exit(status)
    sys.exit(status)
