"""``bikefmu build [--out DIR] [--params SET] [--native]``: build the project's FMUs.

BicyclePlant.fmu and SteeringController.fmu; with ``--native`` also
SteeringControllerNative.fmu and BicyclePlantNative.fmu (the controller and the plant compiled
from C with zig for every platform of :mod:`fmukit.platforms`, no Python needed).  Each FMU is built in a temporary directory and written
into DIR atomically (:func:`cosim.engine.files.write_atomic`): DIR holds the previous FMU or
the complete new one, never a part.  Exit status 2 for a bad parameter set or a DIR that is
(or is under) a file, 1 if a native build fails or an FMU cannot be written (a full disk; one
line, the previous FMU kept).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from cosim.cli.common import (
    SUMMARIES,
    bicycle_parameters,
    fail,
    output_dir_problem,
    reports_errors,
    subcommand,
)

#: the prefix of its error messages (as of the top-level command)
PROG = "bikefmu"


@reports_errors(PROG)
def _build(args: argparse.Namespace) -> int:
    from cosim.engine.files import WriteError, write_atomic
    from fmu_controller.build import build_controller_fmu
    from fmu_plant.fmu.build import build_plant_fmu
    from fmukit.source_fmu import NativeBuildError

    params = bicycle_parameters(args.params)
    out = Path(args.out)
    problem = output_dir_problem("--out", out)
    if problem:
        return fail(problem, PROG)
    builds = [lambda d: build_plant_fmu(d, params), build_controller_fmu]
    if args.native:
        from fmu_controller.build_native import build_native_controller_fmu
        from fmu_plant.fmu.build_native import build_native_plant_fmu
        builds += [build_native_controller_fmu, lambda d: build_native_plant_fmu(d, params)]
    try:
        for build in builds:
            with tempfile.TemporaryDirectory(prefix="bikefmu-build-") as stage:
                built = build(Path(stage))
                print(write_atomic(out / built.name, [built.read_bytes()]))
    except WriteError as err:
        fail(str(err), PROG)
        return 1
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
                             "FMUs with binaries for Linux, Windows and macOS (no "
                             "Python needed)")
    parser.set_defaults(func=_build)
