"""``bikefmu export ssp|osp|modelica``: a scenario for third-party engines, the plant as Modelica.

* ``bikefmu export ssp SCENARIO -o FILE [--set KEY=VALUE ...]``: an SSP 1.0 package
  (:mod:`cosim.ssp`);
* ``bikefmu export osp SCENARIO -o DIR [--set KEY=VALUE ...]``: ``DIR/OspSystemStructure.xml``
  with the FMUs beside it (:mod:`cosim.osp`);
* ``bikefmu export modelica [--params SET] [--mode servo|torque] [--standalone] -o FILE``: the
  plant as Modelica source (:mod:`fmu_plant.modelica`).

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


def _fail(message: str) -> int:
    print(" ".join(f"bikefmu export: error: {message}".split()), file=sys.stderr)
    return 2


def _scenario_export(args: argparse.Namespace) -> int:
    from cosim.osp import write_osp
    from cosim.run_cli import parse_overrides
    from cosim.scenario import ScenarioError, load_scenario, resolve_scenario
    from cosim.ssp import ExportWarning, write_ssp

    write = write_ssp if args.format == "ssp" else write_osp
    try:
        overrides = parse_overrides(args.set)
    except ValueError as err:
        return _fail(str(err))
    try:
        scenario = load_scenario(resolve_scenario(args.scenario), overrides)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ExportWarning)
            written = write(scenario, args.output)
    except ScenarioError as err:
        return _fail(str(err))
    except OSError as err:
        return _fail(f"{err.filename or args.output}: cannot write: {err.strerror or err}")
    for w in caught:
        print(" ".join(f"bikefmu export: warning: {w.message}".split()), file=sys.stderr)
    print(written)
    return 0


def _modelica(args: argparse.Namespace) -> int:
    from fmu_plant.params import ParameterError, get_parameters

    try:
        params = get_parameters(args.params)
    except (ParameterError, OSError) as err:
        return _fail(f"--params {args.params}: {err}")
    from fmu_plant.modelica import export_modelica
    try:
        written = export_modelica(Path(args.output), params, args.mode, args.standalone)
    except OSError as err:
        return _fail(f"{err.filename or args.output}: cannot write: {err.strerror or err}")
    print(written)
    return 0


def _scenario_parser(formats: argparse._SubParsersAction, name: str, help_text: str,
                     metavar: str, output: str) -> None:
    parser = formats.add_parser(name, help=help_text, description=help_text)
    parser.add_argument("scenario", metavar="SCENARIO",
                        help="scenario file, or the name of a shipped scenario")
    parser.add_argument("-o", "--output", required=True, metavar=metavar,
                        help=output)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a field by dotted key, e.g. experiment.stop=5 (repeatable)")
    parser.set_defaults(func=_scenario_export)


def add_export_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``bikefmu export ssp|osp|modelica``."""
    parser = subparsers.add_parser("export", help="export a scenario (SSP, OSP) or the plant "
                                                  "(Modelica)")
    formats = parser.add_subparsers(dest="format", required=True, metavar="FORMAT")
    _scenario_parser(formats, "ssp", "write a scenario as an SSP 1.0 package (.ssp)",
                     "FILE", "the .ssp package to write")
    _scenario_parser(formats, "osp", "write a scenario as OspSystemStructure.xml + FMUs",
                     "DIR", "directory of OspSystemStructure.xml and the FMUs")
    modelica = formats.add_parser("modelica", help="write the plant as Modelica source",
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
