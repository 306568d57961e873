"""``bikefmu export ssp|osp|modelica``: a scenario for third-party engines, the plant as Modelica.

* ``bikefmu export ssp SCENARIO -o FILE [--set KEY=VALUE ...]``: an SSP 1.0 package
  (:mod:`cosim.export.ssp`);
* ``bikefmu export osp SCENARIO -o DIR [--set KEY=VALUE ...]``: ``DIR/OspSystemStructure.xml``
  with the FMUs beside it (:mod:`cosim.export.osp`);
* ``bikefmu export modelica [--params SET] [--mode servo|torque] [--standalone] -o FILE``: the
  plant as Modelica source (:mod:`fmu_plant.fmu.modelica`).

SCENARIO and ``--set`` are as for ``bikefmu run``.  What the format cannot express (delays,
step multiples, a coupling other than Jacobi) is printed as ``bikefmu export: warning: ...``
lines on stderr.  Exit status: 0 on success, 2 for bad input (one line on stderr naming the
file or key).
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from cosim.cli.common import (
    SUMMARIES,
    ArgError,
    add_set_option,
    bicycle_parameters,
    fail,
    parse_overrides,
    reports_errors,
    shipped_path,
    subcommand,
)

PROG = "bikefmu export"


@reports_errors(PROG)
def _scenario_export(args: argparse.Namespace) -> int:
    from cosim.engine.model import ScenarioError
    from cosim.export.osp import write_osp
    from cosim.export.ssp import ExportWarning, write_ssp
    from cosim.project import load_scenario

    write = write_ssp if args.format == "ssp" else write_osp
    overrides = parse_overrides(args.set)
    try:
        scenario = load_scenario(shipped_path(args.scenario), overrides)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ExportWarning)
            written = write(scenario, args.output)
    except ScenarioError as err:
        return fail(str(err), PROG)
    except OSError as err:
        return fail(f"{err.filename or args.output}: cannot write: {err.strerror or err}", PROG)
    for w in caught:
        print(" ".join(f"{PROG}: warning: {w.message}".split()), file=sys.stderr)
    print(written)
    return 0


@reports_errors(PROG)
def _modelica(args: argparse.Namespace) -> int:
    from fmu_plant.fmu.modelica import export_modelica

    try:
        params = bicycle_parameters(args.params)
    except ArgError as err:
        raise ArgError(f"--params {args.params}: {err}") from None
    try:
        written = export_modelica(Path(args.output), params, args.mode, args.standalone)
    except OSError as err:
        return fail(f"{err.filename or args.output}: cannot write: {err.strerror or err}", PROG)
    print(written)
    return 0


def _scenario_parser(formats: argparse._SubParsersAction, name: str, help_text: str,
                     metavar: str, output: str) -> None:
    parser = subcommand(formats, name, help=help_text, description=help_text)
    parser.add_argument("scenario", metavar="SCENARIO",
                        help="scenario file, or the name of a shipped scenario")
    parser.add_argument("-o", "--output", required=True, metavar=metavar,
                        help=output)
    add_set_option(parser)
    parser.set_defaults(func=_scenario_export)


def add_export_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``bikefmu export ssp|osp|modelica``."""
    parser = subcommand(subparsers, "export", help=SUMMARIES["export"])
    formats = parser.add_subparsers(dest="format", required=True, metavar="FORMAT")
    _scenario_parser(formats, "ssp", "write a scenario as an SSP 1.0 package (.ssp)",
                     "FILE", "the .ssp package to write")
    _scenario_parser(formats, "osp", "write a scenario as OspSystemStructure.xml + FMUs",
                     "DIR", "directory of OspSystemStructure.xml and the FMUs")
    modelica = subcommand(formats, "modelica", help="write the plant as Modelica source",
                          description="Write the nonlinear plant as a Modelica model.")
    modelica.add_argument("--params", default="paper", metavar="SET",
                          help="parameter set: paper, benchmark or a .toml/.json file "
                               "(default: paper)")
    modelica.add_argument("--mode", choices=("servo", "torque"), default="servo",
                          help="plant inputs: steer servo or torques (default: servo)")
    modelica.add_argument("--standalone", action="store_true",
                          help="declare the connectors locally (no Modelica library needed)")
    modelica.add_argument("-o", "--output", required=True, metavar="FILE",
                          help="the .mo file to write")
    modelica.set_defaults(func=_modelica)
