"""The ``bikefmu`` command line: ``main(argv)`` and ``build_parser()``.

Each subcommand lives in its own module of this package (``cosim.cli.NAME``) with a small
``add_NAME_parser(subparsers)`` function; it adds its parser and sets ``func``, a handler
taking the parsed arguments and returning the exit status.  The subcommands and their
one-line summaries are :data:`cosim.cli.common.SUMMARIES`; :func:`main` imports only the
module of the subcommand that runs, so ``bikefmu --help`` and ``bikefmu --version`` import
none of them.  Shared helpers (one-line errors, ``--set``): :mod:`cosim.cli.common`.

A closed standard output (``bikefmu run --list | head -1``) ends the command quietly with
status 1, as Python's documentation recommends, instead of a BrokenPipeError traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence
from importlib.metadata import PackageNotFoundError, version

from cosim.cli.common import SUMMARIES


def package_version() -> str:
    """The installed distribution's version (``bikefmu --version``), "unknown" without one."""
    try:
        return version("bikefmu")
    except PackageNotFoundError:
        return "unknown"


def register(subparsers: argparse._SubParsersAction, name: str) -> None:
    """Import ``cosim.cli.NAME`` and add the parser of subcommand ``name``."""
    module = importlib.import_module(f"cosim.cli.{name}")
    getattr(module, f"add_{name}_parser")(subparsers)


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The top-level parser with every subcommand, or with the full parser of subcommand
    ``only`` alone and a summary entry (no module imported) for the others."""
    parser = argparse.ArgumentParser(
        prog="bikefmu", description="Autonomous bicycle (Whipple model) FMI co-simulation tools."
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {package_version()}")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, summary in SUMMARIES.items():
        if only is None or name == only:
            register(subparsers, name)
        else:
            subparsers.add_parser(name, help=summary)
    return parser


def _quiet_broken_pipe() -> int:
    """After a write to a closed standard output: send further output (the interpreter's
    final flush) to /dev/null and return the exit status 1."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    return 1


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``bikefmu`` with ``argv`` (default: ``sys.argv[1:]``) and return the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    command = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(command if command in SUMMARIES else "")
    try:
        args = parser.parse_args(argv)
        status = args.func(args)
        sys.stdout.flush()
        return status
    except BrokenPipeError:
        return _quiet_broken_pipe()
