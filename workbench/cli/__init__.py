"""The command line: ``workbench <command> [options]``, a thin layer over the library.

One module per command (:data:`COMMANDS`, in the order of ``--help``): its ``HELP``, its
``configure(parser, plugins)`` adding the command's options to its sub-parser, and its
``run(args) -> int`` calling the library functions a Python user calls and printing what
they return. What several commands share is in modules named for what they hold:
:mod:`~workbench.cli.option_types`, :mod:`~workbench.cli.run_options`,
:mod:`~workbench.cli.parameter_options`, :mod:`~workbench.cli.deprecated_options`,
:mod:`~workbench.cli.linearisation`, :mod:`~workbench.cli.system_file`,
:mod:`~workbench.cli.argument_parser` and :mod:`~workbench.cli.error_output`.

Bad input ends with one line ``error: …`` on stderr and exit status 2, no traceback: every
number option is read by :mod:`workbench.core.numerals` (ASCII decimal notation only), the
JSON files by bounded readers. So does an output that cannot be written (a full disk, a
read-only directory, also behind ``> file``: the writers of
:mod:`workbench.core.output_file` and :mod:`workbench.core.output_directory` name the
option) and memory that runs out after the estimate let the work start.

``--help`` of every command builds every sub-parser: the command modules import nothing
heavy (numpy, scipy, sympy, casadi …) at module level, only inside ``run``.
"""

from __future__ import annotations

import argparse
import sys

from workbench.cli import (
    baselines,
    bench,
    calibrate,
    certify,
    codegen,
    compare,
    derive,
    freq,
    margin,
    reproduce,
    road,
    roots,
    simulate,
    sweep,
    table3,
)
from workbench.cli.argument_parser import OneLineParser, UsageError, VersionAction
from workbench.cli.error_output import (
    StdoutFailed,
    guarded_stdout,
    interrupted,
    one_line,
    stdout_gone,
)
from workbench.cli.parameter_options import plugins_named
from workbench.core.interruption import Interrupted, checkpoint, received, signal_handlers

__all__ = ["COMMANDS", "UsageError", "build_parser", "main"]

#: The commands by name, in the order ``workbench --help`` lists them: each a module with
#: ``HELP``, ``configure(parser, plugins)`` and ``run(args) -> int``.
COMMANDS = {
    "simulate": simulate, "table3": table3, "road": road, "derive": derive,
    "codegen": codegen, "freq": freq, "margin": margin, "roots": roots,
    "certify": certify, "compare": compare, "sweep": sweep, "calibrate": calibrate,
    "baselines": baselines, "bench": bench, "reproduce": reproduce,
}


def build_parser(plugins=()) -> argparse.ArgumentParser:
    """The parser; ``plugins``: plug-in controllers whose parameters become flags."""
    parser = OneLineParser(prog="workbench", description="Control-design workbench for an "
                           "active quarter-car suspension with actuator delay (Yao et al., "
                           "J. Vibroengineering 21(3), 2019): simulate, verify, generate C, "
                           "analyse.")
    parser.add_argument("--version", action=VersionAction,
                        help="show the version and exit")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    for name, command in COMMANDS.items():
        command_parser = sub.add_parser(name, help=command.HELP)
        command.configure(command_parser, plugins)
        command_parser.set_defaults(func=command.run)  # looked up now: tests may replace it
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``workbench`` console script.

    Exit status: 0 done; 2 bad input, an unusable tool, an output that cannot be written
    (a full disk, also behind ``> file``) or memory that ran out (one ``error: …`` line);
    130/143 interrupted by SIGINT/SIGTERM (one line; outputs are left as they were before
    the command); 141 when the reader of stdout went away (``| head``).
    """
    from workbench.codegen.compiler import CompilerError
    from workbench.core.extras import MissingExtra
    argv = sys.argv[1:] if argv is None else list(argv)
    with signal_handlers(), guarded_stdout():
        try:
            parser = build_parser(plugins_named(argv))
            args = parser.parse_args(argv)
            args.argv = argv
            status = args.func(args)
            checkpoint()  # an interrupt some library swallowed still ends the command
            sys.stdout.flush()  # a full disk behind `> file` fails here, not at exit
            return status
        except Interrupted as exc:
            return interrupted(exc.signum)
        except KeyboardInterrupt:
            return interrupted(received() or 2)
        except BrokenPipeError:
            return stdout_gone()
        except (UsageError, ValueError, CompilerError, MissingExtra, StdoutFailed,
                MemoryError, OSError) as exc:
            if received():  # a library turned the interrupt into another error
                return interrupted(received())
            print(f"error: {one_line(exc)}", file=sys.stderr)
            if isinstance(exc, StdoutFailed):
                stdout_gone()  # what is still buffered would fail again at exit
            return 2
        except Exception:
            if received():  # e.g. nbclient's clean-up failing after the interrupt
                return interrupted(received())
            raise
