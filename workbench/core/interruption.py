"""Interruption: SIGINT and SIGTERM end a command cleanly, never half-way through a write.

Python turns SIGINT into ``KeyboardInterrupt`` but lets SIGTERM kill the process at once,
so ``finally`` blocks (temporary directories, half-built outputs) never run. Under
:func:`signal_handlers` both signals raise :class:`Interrupted` at the first delivery, so
every clean-up runs; a second signal during the clean-up is remembered, not raised, so the
clean-up itself finishes. :func:`deferred_signals` holds both signals back while an output
is moved into place (a few renames), so that an interrupt lands before or after, never in
between.

Examples
--------
>>> with deferred_signals():
...     pass  # renames here are never interrupted half-way
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading

__all__ = ["Interrupted", "checkpoint", "deferred_signals", "exit_status", "received",
           "signal_handlers"]

_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_received: list[int] = []


class Interrupted(BaseException):
    """A SIGINT or SIGTERM arrived (``signum``); a ``BaseException`` like
    ``KeyboardInterrupt``, so ``except Exception`` does not swallow it."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _handler(signum, frame) -> None:
    first = not _received
    _received.append(signum)
    if first:
        raise Interrupted(signum)


def received() -> int | None:
    """The first signal received under :func:`signal_handlers` (``None`` if none)."""
    return _received[0] if _received else None


def checkpoint() -> None:
    """Raise :class:`Interrupted` if a signal arrived: a library that catches everything
    (a bare ``except:``) may have swallowed the first raise; long jobs call this between
    their stages so that such an interrupt still ends them."""
    if _received:
        raise Interrupted(_received[0])


def exit_status(signum: int) -> int:
    """The shell's status for a command ended by ``signum``: 130 (SIGINT), 143 (SIGTERM)."""
    return 128 + int(signum)


@contextlib.contextmanager
def signal_handlers():
    """Within: SIGINT and SIGTERM raise :class:`Interrupted` once (then only recorded).

    Installs nothing outside the main thread (signals are delivered there only).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _received.clear()
    previous = {s: signal.signal(s, _handler) for s in _SIGNALS}
    hook = sys.unraisablehook
    sys.unraisablehook = _unraisable(hook)
    try:
        yield
    finally:
        sys.unraisablehook = hook
        for s, handler in previous.items():
            signal.signal(s, handler)
        # The command is over: its signal must not end a later one in this process (a
        # library call's checkpoint, another command run in-process).
        _received.clear()


def _unraisable(hook):
    """``sys.unraisablehook`` that is silent about :class:`Interrupted`: a signal that
    lands in a weakref callback or a ``__del__`` (e.g. inside the import machinery) cannot
    propagate, and Python would print its traceback; it is recorded all the same, and the
    next :func:`checkpoint` ends the command with its one line. Anything else goes to
    ``hook``."""
    def quiet(unraisable) -> None:
        if not isinstance(unraisable.exc_value, Interrupted):
            hook(unraisable)
    return quiet


@contextlib.contextmanager
def deferred_signals():
    """Within: SIGINT and SIGTERM are only recorded; one that arrived is raised again on
    exit, to whatever handler was in place before (so it acts as if it came just after).

    A handler swap rather than ``pthread_sigmask``: the mask is per thread, and a process
    with other threads (tqdm's monitor, the notebook client's) would still take the signal.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    arrived: list[int] = []
    previous = {s: signal.signal(s, lambda signum, frame: arrived.append(signum))
                for s in _SIGNALS}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        if arrived:
            signal.raise_signal(arrived[0])
