"""``bikefmu params show|check``: the bicycle parameter sets.

``show [--params SET] [--json]`` prints a set as a table (key, value, unit, meaning) or as one
JSON object of file keys; ``check FILE`` prints ``FILE: ok`` or the error (exit status 2).
"""

from __future__ import annotations

import argparse
import json

from cosim.cli.common import (
    SUMMARIES,
    bicycle_parameters,
    fail,
    reports_errors,
    subcommand,
)

#: the prefix of its error messages (as of the top-level command)
PROG = "bikefmu"


@reports_errors(PROG)
def _show(args: argparse.Namespace) -> int:
    from fmu_plant.model.params import FIELD_INFO

    values = bicycle_parameters(args.params).to_dict()
    if args.json:
        print(json.dumps(values))
        return 0
    print(f"parameter set: {args.params}")
    width = max(len(info.key) for info in FIELD_INFO)
    for info in FIELD_INFO:
        print(f"{info.key:<{width}}  {values[info.key]!r:>22}  {info.unit:<7}  {info.doc}")
    return 0


def _check(args: argparse.Namespace) -> int:
    from fmu_plant.model.params import ParameterError, load

    try:
        load(args.file)
    except OSError as err:
        return fail(f"{args.file}: {err.strerror or err}")
    except ParameterError as err:
        return fail(f"{args.file}: {err}")
    print(f"{args.file}: ok")
    return 0


def add_params_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``bikefmu params show|check``."""
    parser = subcommand(subparsers, "params", help=SUMMARIES["params"])
    actions = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    show = subcommand(actions, "show", help="print a parameter set")
    show.add_argument(
        "--params", default="paper", metavar="SET",
        help="built-in set (paper, benchmark) or a .toml/.json file (default: paper)",
    )  # fmt: skip
    show.add_argument("--json", action="store_true", help="print one JSON object of file keys")
    show.set_defaults(func=_show)
    check = subcommand(actions, "check", help="validate a parameter file")
    check.add_argument("file", metavar="FILE", help=".toml or .json parameter file")
    check.set_defaults(func=_check)
