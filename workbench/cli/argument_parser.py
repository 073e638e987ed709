"""The parser of the command line: bad input is one :class:`UsageError` (one ``error: …``
line, exit status 2, no usage dump), and ``--version``."""

from __future__ import annotations

import argparse

__all__ = ["OneLineParser", "UsageError", "VersionAction"]


class UsageError(Exception):
    """Bad command-line input (reported as ``error: …``, exit 2)."""


class OneLineParser(argparse.ArgumentParser):
    """The parser of ``workbench`` and of each command: an error is a :class:`UsageError`
    (argparse would print the usage and exit)."""

    def error(self, message):  # one line, no usage dump
        raise UsageError(message)


class VersionAction(argparse.Action):
    """``--version``: ``workbench.__version__`` (the one definition, which the package's
    metadata is built from)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS,
                 help=None):
        super().__init__(option_strings, dest, nargs=0, default=default, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        from workbench.core.provenance import version
        print(f"{parser.prog} {version()}")
        parser.exit()
