"""The ``bikefmu`` command line.

Each subcommand is registered by a small ``add_*_parser(subparsers)`` function listed in
``SUBCOMMANDS``; it adds its parser and sets ``func``, a handler taking the parsed arguments
and returning the exit status.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence

from cosim.build_cli import add_build_parser
from cosim.export_cli import add_export_parser
from cosim.run_cli import add_run_parser
from cosim.sweep_cli import add_sweep_parser
from fmu_plant.analysis_cli import add_analyze_parser
from fmu_plant.params import FIELD_INFO, ParameterError, get_parameters, load


def _fail(message: str) -> int:
    """Print one line to stderr and return the error exit status."""
    print(" ".join(message.split()), file=sys.stderr)
    return 2


def _params_show(args: argparse.Namespace) -> int:
    try:
        params = get_parameters(args.params)
    except (ParameterError, OSError) as err:
        return _fail(f"bikefmu: error: {err}")
    values = params.to_dict()
    if args.json:
        print(json.dumps(values))
        return 0
    print(f"parameter set: {args.params}")
    width = max(len(info.key) for info in FIELD_INFO)
    for info in FIELD_INFO:
        print(f"{info.key:<{width}}  {values[info.key]!r:>22}  {info.unit:<7}  {info.doc}")
    return 0


def _params_check(args: argparse.Namespace) -> int:
    try:
        load(args.file)
    except OSError as err:
        return _fail(f"{args.file}: {err.strerror or err}")
    except ParameterError as err:
        return _fail(f"{args.file}: {err}")
    print(f"{args.file}: ok")
    return 0


def add_params_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``bikefmu params show|check``."""
    parser = subparsers.add_parser("params", help="show or check bicycle parameter sets")
    actions = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    show = actions.add_parser("show", help="print a parameter set")
    show.add_argument(
        "--params", default="paper", metavar="SET",
        help="built-in set (paper, benchmark) or a .toml/.json file (default: paper)",
    )  # fmt: skip
    show.add_argument("--json", action="store_true", help="print one JSON object of file keys")
    show.set_defaults(func=_params_show)
    check = actions.add_parser("check", help="validate a parameter file")
    check.add_argument("file", metavar="FILE", help=".toml or .json parameter file")
    check.set_defaults(func=_params_check)


SUBCOMMANDS: list[Callable[[argparse._SubParsersAction], None]] = [
    add_params_parser,
    add_analyze_parser,
    add_build_parser,
    add_run_parser,
    add_sweep_parser,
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


if __name__ == "__main__":
    sys.exit(main())
