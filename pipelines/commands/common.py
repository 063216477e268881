"""What the command modules share: error reporting and command groups shared between modules."""

from __future__ import annotations

import argparse
import functools
import sys

__all__ = ["reports_errors", "command_group"]


def reports_errors(func):
    """Turn bad input (ValueError, hence every ContractError) into a message and exit status 2."""

    @functools.wraps(func)
    def wrapper(args: argparse.Namespace) -> int:
        try:
            return func(args)
        except ValueError as exc:
            print(f"skyrange: error: {exc}", file=sys.stderr)
            return 2

    return wrapper


def command_group(subparsers, name: str, help_text: str):
    """The sub-subparsers of command ``name``, created or shared with other command modules."""
    parser = subparsers.choices.get(name)
    if parser is None:
        parser = subparsers.add_parser(name, help=help_text, description=help_text)
        return parser.add_subparsers(dest=f"{name}_command", metavar="COMMAND", required=True)
    for action in parser._actions:  # argparse offers no public accessor for this
        if isinstance(action, argparse._SubParsersAction):
            return action
    raise RuntimeError(f"command {name!r} exists and has no subcommands to add to")
