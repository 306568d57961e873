"""``bikefmu build [--out DIR] [--params SET] [--native]``: build the project's FMUs.

BicyclePlant.fmu and SteeringController.fmu; with ``--native`` also
SteeringControllerNative.fmu and BicyclePlantNative.fmu (the controller and the plant compiled
from C with gcc, no Python needed).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _build(args: argparse.Namespace) -> int:
    from fmu_controller.build import build_controller_fmu
    from fmu_plant.build import build_plant_fmu
    from fmu_plant.params import ParameterError, get_parameters

    try:
        params = get_parameters(args.params)
    except (ParameterError, OSError) as err:
        print(" ".join(f"bikefmu: error: {err}".split()), file=sys.stderr)
        return 2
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
            print(f"bikefmu: error: {err}", file=sys.stderr)
            return 1
    return 0


def add_build_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``bikefmu build``."""
    parser = subparsers.add_parser("build", help="build BicyclePlant.fmu and SteeringController.fmu")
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
