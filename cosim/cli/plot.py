"""``bikefmu plot CSV VAR [VAR ...] [--out PNG]``: any recorded variables of a run's result
file against time.

CSV is a result file of ``bikefmu run`` (or ``cosim.write_csv``) with its sidecar
``NAME.json`` next to it (:func:`cosim.engine.resultfile.read_result`); the figure
(:func:`cosim.plot.variables_figure`) has one panel per unit, the units from the sidecar in
the axis labels and a legend of the variables.  The PNG goes to ``--out`` (default:
``NAME_plot.png`` next to the CSV), written atomically; its path is printed.

Exit status: 0 on success; 2 for a CSV or sidecar that cannot be read, or a VAR that is not a
column (one line on stderr, listing the available variables); 1 if the PNG cannot be written
(one line; the previous file kept).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from cosim.cli.common import SUMMARIES, fail, reports_errors, subcommand

PROG = "bikefmu plot"


@reports_errors(PROG)
def _plot(args: argparse.Namespace) -> int:
    from cosim.engine.resultfile import ResultFileError, read_result
    from cosim.plot import plot_variables

    csv = Path(args.csv)
    try:
        result = read_result(csv)
    except ResultFileError as err:
        return fail(str(err), PROG)
    out = Path(args.out) if args.out else csv.with_name(f"{csv.stem}_plot.png")
    try:
        print(plot_variables(result, args.variables, out))
    except ValueError as err:  # a variable that is not a column
        return fail(f"{csv}: {err}", PROG)
    return 0


def add_plot_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``bikefmu plot``."""
    parser = subcommand(subparsers, "plot", help=SUMMARIES["plot"],
                        description="Plot variables of a run's result file against time "
                                    "(units from its JSON sidecar NAME.json).")
    parser.add_argument("csv", metavar="CSV",
                        help="a run's CSV file, with its sidecar NAME.json next to it")
    parser.add_argument("variables", nargs="+", metavar="VAR",
                        help="a recorded variable (a column: component.variable)")
    parser.add_argument("--out", metavar="PNG",
                        help="the PNG file (default: NAME_plot.png next to the CSV)")
    parser.set_defaults(func=_plot)
