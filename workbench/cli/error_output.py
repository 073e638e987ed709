"""How a command that cannot finish ends: one line on stderr and an exit status.

``error: …`` and 2 for bad input, an unusable tool, an output that cannot be written
(a full disk, also behind ``> file``: :class:`StdoutFailed`) or memory that ran out
(:func:`one_line`); ``error: interrupted (SIGINT)`` and 130/143 for a signal
(:func:`interrupted`); 141, silently, when the reader of stdout went away
(:func:`stdout_gone`).
"""

from __future__ import annotations

import contextlib
import os
import sys

from workbench.core.interruption import exit_status

__all__ = ["StdoutFailed", "guarded_stdout", "interrupted", "one_line", "stdout_gone"]


class StdoutFailed(Exception):
    """Writing to stdout failed (not a closed pipe: a full disk or an I/O error behind
    ``> file``); ``error`` is the ``OSError``."""

    def __init__(self, error: OSError) -> None:
        super().__init__(str(error))
        self.error = error


def one_line(exc: BaseException) -> str:
    """The ``error:`` line of an exception main reports."""
    from workbench.core.memory import BUDGET_ENV
    from workbench.core.output_file import failure_reason
    if isinstance(exc, StdoutFailed):
        return f"stdout: cannot write the output ({failure_reason(exc.error)})"
    if isinstance(exc, MemoryError):
        # The estimate let the work start: the user's budget, or a wrong estimate.
        budget = os.environ.get(BUDGET_ENV)
        why = (f"${BUDGET_ENV}={budget} allowed it" if budget else
               "the estimate made before it was too low (please report it)")
        detail = " ".join(str(exc).split()) or "MemoryError"
        return f"out of memory ({detail}): {why}; make the work smaller"
    if isinstance(exc, OSError):
        # No writer converted it (each output option has its own message): still one line.
        where = f" ({exc.filename})" if exc.filename else ""
        return f"cannot complete the command: {failure_reason(exc)}{where}"
    text = str(exc).strip()
    return text.splitlines()[0] if text else exc.__class__.__name__


class _StdoutGuard:
    """``sys.stdout`` while a command runs: a failed write raises :class:`StdoutFailed`
    (``BrokenPipeError`` passes unchanged: the reader went away, status 141)."""

    def __init__(self, stream) -> None:
        self._stream = stream

    def _guard(self, call, *args):
        try:
            return call(*args)
        except BrokenPipeError:
            raise
        except OSError as exc:
            raise StdoutFailed(exc) from None

    def write(self, text: str) -> int:
        return self._guard(self._stream.write, text)

    def writelines(self, lines) -> None:
        return self._guard(self._stream.writelines, lines)

    def flush(self) -> None:
        return self._guard(self._stream.flush)

    def __getattr__(self, name):
        return getattr(self._stream, name)


@contextlib.contextmanager
def guarded_stdout():
    """``sys.stdout`` behind :class:`_StdoutGuard` for the duration of the block."""
    stream = sys.stdout
    sys.stdout = _StdoutGuard(stream)
    try:
        yield
    finally:
        sys.stdout = stream


def interrupted(signum: int) -> int:
    """Say which signal ended the command; its exit status (130 SIGINT, 143 SIGTERM)."""
    import signal
    print(f"error: interrupted ({signal.Signals(signum).name})", file=sys.stderr)
    return exit_status(signum)


def stdout_gone() -> int:
    """Stdout's reader went away: stdout to ``/dev/null``, exit status 141."""
    # Python would report the broken pipe again when it flushes stdout at exit.
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass
    return 141
