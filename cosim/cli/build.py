"""``bikefmu build [--out DIR] [--params SET] [--native]``: build the project's FMUs.

BicyclePlant.fmu and SteeringController.fmu; with ``--native`` also
SteeringControllerNative.fmu and BicyclePlantNative.fmu (the controller and the plant compiled
from C with gcc, no Python needed).  Exit status 2 for a bad parameter set, 1 if a native build
fails.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cosim.cli.common import (
    SUMMARIES,
    bicycle_parameters,
    reports_errors,
    subcommand,
)

#: the prefix of its error messages (as of the top-level command)
PROG = "bikefmu"


@reports_errors(PROG)
def _build(args: argparse.Namespace) -> int:
    from fmu_controller.build import build_controller_fmu
    from fmu_plant.build import build_plant_fmu

    params = bicycle_parameters(args.params)
    out = Path(args.out)
    print(build_plant_fmu(out, params))
    print(build_controller_fmu(out))
    if args.native:
        from fmu_controller.build_native import NativeBuildError, build_native_controller_fmu
        from fmu_plant.build_native import build_native_plant_fmu
        try:
            print(build_native_controller_fmu(out))
            print(build_native_plant_fmu(out, params))
        except NativeBuildError as err:
            print(f"{PROG}: error: {err}", file=sys.stderr)
            return 1
    return 0


def add_build_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``bikefmu build``."""
    parser = subcommand(subparsers, "build",
                        help=SUMMARIES["build"])
    parser.add_argument("--out", default="dist", metavar="DIR",
                        help="output directory (default: dist)")
    parser.add_argument("--params", default="paper", metavar="SET",
                        help="plant parameter set: paper, benchmark or a .toml/.json file "
                             "(default: paper)")
    parser.add_argument("--native", action="store_true",
                        help="also build SteeringControllerNative.fmu and "
                             "BicyclePlantNative.fmu: the controller and the plant as C source "
                             "FMUs with binaries compiled by gcc (no Python needed)")
    parser.set_defaults(func=_build)
