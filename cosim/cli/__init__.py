"""The ``bikefmu`` command line: ``main(argv)`` and ``build_parser()``.

Each subcommand lives in its own module of this package with a small
``add_*_parser(subparsers)`` function listed in ``SUBCOMMANDS``; it adds its parser and sets
``func``, a handler taking the parsed arguments and returning the exit status.  Shared
helpers (one-line errors, ``--set``): :mod:`cosim.cli.common`.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence

from cosim.cli.analyze import add_analyze_parser
from cosim.cli.build import add_build_parser
from cosim.cli.export import add_export_parser
from cosim.cli.montecarlo import add_montecarlo_parser
from cosim.cli.params import add_params_parser
from cosim.cli.run import add_run_parser
from cosim.cli.sweep import add_sweep_parser

SUBCOMMANDS: list[Callable[[argparse._SubParsersAction], None]] = [
    add_params_parser,
    add_analyze_parser,
    add_build_parser,
    add_run_parser,
    add_sweep_parser,
    add_montecarlo_parser,
    add_export_parser,
]


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every registered subcommand."""
    parser = argparse.ArgumentParser(
        prog="bikefmu", description="Autonomous bicycle (Whipple model) FMI co-simulation tools."
    )
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for register in SUBCOMMANDS:
        register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``bikefmu`` with ``argv`` (default: ``sys.argv[1:]``) and return the exit status."""
    args = build_parser().parse_args(argv)
    return args.func(args)
