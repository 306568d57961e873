"""``bikefmu run SCENARIO [--set KEY=VALUE ...] [--output-dir DIR] [--loop auto|python|compiled]
[--quiet]`` and ``bikefmu run --list``.

SCENARIO is a scenario file or the name of a shipped scenario (``scenarios/NAME.toml``).
``--set`` overrides any field by its dotted key (``experiment.stop=5``,
``components.controller.start.c1=-3``; :mod:`cosim.cli.common`).  The CSV and PNG go to
``outputs.csv``/``outputs.plot`` (default ``NAME.csv``/``NAME.png``) inside ``--output-dir``
(default: the current directory).  The rows are streamed to ``NAME.csv.PID-TOKEN.part`` (a
name of this run alone) as the run goes and the CSV is completed at the end
(:mod:`cosim.engine.storage`); both files are written atomically (a previous file stays until
the new one is complete).  ``--loop`` picks the
master's stepping loop (:func:`cosim.engine.master.simulate`; the CSV's ``loop`` line says
which ran).  On a terminal, a run that takes more than PROGRESS_DELAY seconds shows a
progress bar of its rows on stderr (``--quiet``: none).

Exit status: 0 on success, 1 if the run failed (files still written) or a file could not be
written (one line on stderr; the previous file kept), 2 for a bad scenario or argument, a run
too large for the disk, or ``--loop compiled`` where it is not available (one line on
stderr), 128 + the signal's number after SIGINT (Ctrl-C: 130), SIGTERM (143) or SIGHUP (129)
during the run (what has been simulated so far is written first, as for any run).  A run of
more than a gigabyte of rows is warned about on stderr before it starts, and a run whose
steer servo was at its rate limit in most of its steps after it ends
(:func:`cosim.project.simulate`, :mod:`cosim.rate_limit`; one line naming the limit and the
fraction).
"""

from __future__ import annotations

import argparse
import logging
import sys
import warnings
from pathlib import Path

from cosim.cli.common import (
    SUMMARIES,
    add_set_option,
    fail,
    output_dir_problem,
    parse_overrides,
    reports_errors,
    shipped_path,
    subcommand,
)

PROG = "bikefmu run"
#: seconds a run goes before its progress bar shows
PROGRESS_DELAY = 1.0


def _paths(scenario, out_dir: Path) -> tuple[Path, Path]:
    """(CSV, PNG) of ``scenario`` in ``out_dir``."""
    return (out_dir / (scenario.outputs.csv or f"{scenario.name}.csv"),
            out_dir / (scenario.outputs.plot or f"{scenario.name}.png"))


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    print(" ".join(f"{PROG}: warning: {message}".split()), file=sys.stderr)


def _list() -> int:
    from cosim.project import shipped_scenarios

    scenarios = shipped_scenarios()
    width = max((len(n) for n in scenarios), default=0)
    for name, shipped in scenarios.items():
        print(f"{name:<{width}}  {shipped.description}")
    return 0


def _run(args: argparse.Namespace) -> int:
    if args.list:
        return _list()
    if args.scenario is None:
        return fail("give a SCENARIO (file or shipped name) or --list", PROG)
    logger = logging.getLogger("cosim")
    if args.verbose:
        handler: logging.Handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("%(name)s: %(message)s"))
        logger.setLevel(logging.DEBUG)
    else:  # the reason of a failure is printed anyway
        handler = logging.NullHandler()
    logger.addHandler(handler)
    logger.propagate = False
    try:
        return _simulate(args)
    finally:
        logger.removeHandler(handler)
        logger.propagate = True


def _progress_bar(scenario, quiet: bool):
    """A tqdm bar of the run's rows on stderr, shown only on a terminal, once the run has
    taken PROGRESS_DELAY seconds, and not with ``--quiet``; erased at the end."""
    from tqdm import tqdm

    return tqdm(total=scenario.experiment.n_steps + 1, desc=scenario.name, unit="row",
                unit_scale=True, delay=PROGRESS_DELAY, leave=False, file=sys.stderr,
                disable=True if quiet else None)


@reports_errors(PROG)
def _simulate(args: argparse.Namespace) -> int:
    from cosim.engine.files import WriteError
    from cosim.engine.master import LoopError, SimulationInterrupted
    from cosim.engine.model import ScenarioError
    from cosim.plot import plot_result
    from cosim.project import load_scenario, simulate

    overrides = parse_overrides(args.set)
    out_dir = Path(args.output_dir)
    try:
        scenario = load_scenario(shipped_path(args.scenario), overrides)
        problem = output_dir_problem("--output-dir", out_dir)
        if problem:
            return fail(problem, PROG)
        csv, png = _paths(scenario, out_dir)
        try:
            with warnings.catch_warnings(), _progress_bar(scenario, args.quiet) as bar:
                warnings.showwarning = _one_line_warning
                result = simulate(scenario, loop=args.loop, csv=csv, progress=bar.update)
        except SimulationInterrupted as stop:
            plot_result(stop.result, png)
            print(f"{stop.result.reason}: {len(stop.result)} rows written to {csv} and {png}",
                  file=sys.stderr)
            return 128 + stop.signal
        plot_result(result, png)
    except (ScenarioError, LoopError) as err:
        return fail(str(err), PROG)
    except WriteError as err:
        fail(str(err), PROG)
        return 1
    except KeyboardInterrupt:  # before the run started (loading, building, initializing)
        print(f"{PROG}: interrupted before the run started; nothing written", file=sys.stderr)
        return 130
    print(f"{scenario.name}: {result.status}, {len(result)} rows, loop latency "
          f"{result.loop_latency!r} s ({result.loop} loop)")
    print(csv)
    print(png)
    if result.status != "ok":
        print(" ".join(f"{PROG}: {scenario.name} failed at t = {result.fail_time!r} s: "
                       f"{result.reason}".split()), file=sys.stderr)
        return 1
    return 0


def add_run_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``bikefmu run``."""
    parser = subcommand(subparsers, "run", help=SUMMARIES["run"],
                        description="Run a co-simulation scenario and write CSV + PNG.")
    parser.add_argument("scenario", nargs="?", metavar="SCENARIO",
                        help="scenario file, or the name of a shipped scenario")
    add_set_option(parser)
    parser.add_argument("--output-dir", default=".", metavar="DIR",
                        help="directory of the CSV and PNG (default: current directory)")
    parser.add_argument("--loop", default="auto", metavar="auto|python|compiled",
                        help="the master's stepping loop: compiled (C), python (the "
                             "reference) or auto (compiled where it can run the scenario; "
                             "default)")
    parser.add_argument("--verbose", action="store_true",
                        help="print the FMUs' log messages on stderr")
    parser.add_argument("--quiet", action="store_true",
                        help="no progress bar (shown on a terminal for runs longer than "
                             f"{PROGRESS_DELAY:g} s)")
    parser.add_argument("--list", action="store_true",
                        help="list the shipped scenarios with their descriptions")
    parser.set_defaults(func=_run)
