"""Options renamed with their former name kept for a release (CHANGELOG.md lists them):
the old name works with one ``warning:`` line on stderr; both names at once is an error."""

from __future__ import annotations

import argparse
import sys

from workbench.core.deprecation import REMOVED_IN

__all__ = ["DeprecatedAlias", "RenamedOption", "deprecated_alias", "given_once"]


def given_once(parser, namespace, dest: str, option: str) -> None:
    """Refuse a value given twice under an option's two names (which would win?)."""
    given = namespace.__dict__.setdefault("_given_names", {})
    if dest in given and given[dest] != option:
        parser.error(f"{given[dest]} and {option} are one option ({dest}): give it once")
    given[dest] = option


class RenamedOption(argparse._StoreAction):
    """An option that has a former name (:class:`DeprecatedAlias`): it stores as usual
    and refuses to be given together with that name."""

    def __call__(self, parser, namespace, values, option_string=None):
        given_once(parser, namespace, self.dest, option_string)
        setattr(namespace, self.dest, values)


class DeprecatedAlias(RenamedOption):
    """An option's former name, kept for a release: it stores what the new name stores and
    says so in one line on stderr."""

    def __init__(self, option_strings, dest, new: str = "", **kwargs):
        self.new = new
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        given_once(parser, namespace, self.dest, option_string)  # before the warning
        print(f"warning: {option_string} is deprecated, use {self.new} (the old name goes "
              f"in {REMOVED_IN})", file=sys.stderr)
        super().__call__(parser, namespace, values, option_string)


def deprecated_alias(parser, old: str, new: str, dest: str, type=None) -> None:
    """Accept ``old`` for ``new`` (hidden from --help; :class:`DeprecatedAlias`)."""
    parser.add_argument(old, dest=dest, type=type, action=DeprecatedAlias, new=new,
                        default=argparse.SUPPRESS, help=argparse.SUPPRESS)
