"""The process's end after an interrupt with daemon threads left: no interpreter
finalization (a thread waking in C during it aborts the process), the streams flushed."""

import subprocess
import sys

import pytest

CHILD = r"""
import atexit, sys, threading
from workbench.cli.process_exit import exit_process
atexit.register(lambda: print("finalized", flush=True))
if sys.argv[2] == "thread":
    threading.Thread(target=threading.Event().wait, daemon=True).start()
print("error: interrupted (SIGINT)", file=sys.stderr)
sys.stdout.write("unflushed")
exit_process(int(sys.argv[1]))
"""


@pytest.mark.parametrize(("status", "thread", "finalized"),
                         [(130, "thread", False), (143, "thread", False),
                          (130, "none", True), (0, "thread", True), (2, "thread", True)])
def test_an_interrupt_with_threads_left_skips_finalization(status, thread, finalized):
    done = subprocess.run([sys.executable, "-c", CHILD, str(status), thread],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == status
    assert done.stdout.startswith("unflushed")  # flushed in both ways
    assert ("finalized" in done.stdout) == finalized
    assert done.stderr.strip() == "error: interrupted (SIGINT)"
