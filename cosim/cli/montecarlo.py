"""``bikefmu montecarlo``: Monte-Carlo studies (``cosim.studies.montecarlo``) from TOML study
files.

::

    bikefmu montecarlo STUDY [--samples N] [--seed S] [--scheduler ADDRESS | --workers N]
                       [--batch-size N] [--output-dir DIR] [--quiet]
    bikefmu montecarlo --list

STUDY is a study file or the name of a shipped study (``scenarios/studies/NAME.toml``).

A co-simulation study runs on the sweep engine (``cosim.studies.distributed``; cluster options
as for ``bikefmu sweep``) and writes ``DIR/NAME_runs.csv`` (one row per run, written as the runs
arrive, atomically at the end), ``DIR/NAME_summary.csv`` (per grid point: the probability of
each outcome class with its Wilson 95 % interval), ``DIR/NAME_probabilities.png`` and
``DIR/NAME_METRIC.png`` (the histogram of the study's ``plots.histogram`` column), and prints
the summary.  A critical-speed study (no co-simulation, in this process) writes
``DIR/NAME_samples.csv`` (the sampled parameters, whether they form a valid bicycle and
omega_c at the study's c1), ``DIR/NAME_summary.csv`` (per gain: the first-order range, the
sampled extremes and the fraction outside), ``DIR/NAME_histogram.png`` and
``DIR/NAME_gains.png``.

Exit status: 0; 130 after Ctrl-C (the runs CSV holds every finished run), 143 after SIGTERM,
129 after SIGHUP; 1 for a lost scheduler (the runs that never ran are "not run" rows, not
counted in a summary) or a file that cannot be written (a full disk; one line); 2 for an
unfinished study's journal in the way, a bad study
file or bad arguments (one line on stderr).
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

from cosim.cli.common import (
    SUMMARIES,
    ArgError,
    add_engine_arguments,
    check_engine_options,
    fail,
    reports_errors,
    shipped_path,
    subcommand,
)

PROG = "bikefmu montecarlo"


def _critical_speed(study, out: Path) -> int:
    from cosim.studies import montecarlo_plots as plots
    from cosim.studies.critical_speed import critical_speed_study
    from cosim.studies.rows import write_rows_csv
    from fmu_plant.model.params import get_parameters

    gains = sorted({study.c1, *study.c1_scan}, reverse=True)
    start = time.perf_counter()
    result = critical_speed_study(get_parameters(study.params), study.random, gains,
                                  study.samples, study.seed, study.invalid)
    seconds = time.perf_counter() - start
    i = gains.index(study.c1)
    samples = [{"sample": j, **{k: float(v[j]) for k, v in result.values.items()},
                "valid": bool(result.valid[j]), "attempts": int(result.attempts[j]),
                "omega_c": float(result.omega_c[i, j])} for j in range(study.samples)]
    summary = result.summary()
    files = [write_rows_csv(samples, out / f"{study.name}_samples.csv"),
             write_rows_csv(summary, out / f"{study.name}_summary.csv"),
             plots.critical_speed_histogram(result, i, out / f"{study.name}_histogram.png",
                                            title=f"{study.name}: c1 = {study.c1:g}, "
                                                  f"params {study.params}"),
             plots.critical_speed_gains(result, out / f"{study.name}_gains.png",
                                        title=f"{study.name}: params {study.params}")]
    for path in files:
        print(f"wrote {path}")
    print(f"{study.samples} samples, {result.corners.shape[1]} box vertices and {len(gains)} "
          f"gains in {seconds:.2f} s; {100 * summary[i]['fraction_invalid']:.1f} % of the "
          "samples are not valid bicycles" + (" (kept)" if study.invalid == "keep" else ""))
    for row in summary:
        print(f"c1 = {row['c1']:g}: omega_c = {row['omega_c']:.4f} rad/s, first-order "
              f"[{row['bound_low']:.4f}, {row['bound_high']:.4f}] (+-{row['bound']:.4f}); "
              f"sampled [{row['min']:.4f}, {row['max']:.4f}] (max |rel| "
              f"{row['max_rel_deviation']:.4f}), std {row['std']:.4f}; outside the bound: "
              f"{100 * row['fraction_outside']:.2f} %; box vertices [{row['corner_min']:.4f}, "
              f"{row['corner_max']:.4f}], {100 * row['corners_outside']:.2f} % outside")
    return 0


def _cosimulation(study, args: argparse.Namespace, out: Path) -> int:
    from cosim.studies import montecarlo
    from cosim.studies import montecarlo_plots as plots
    from cosim.studies.cluster import connect
    from cosim.studies.outcomes import CLASSES
    from cosim.studies.rows import write_rows_csv

    runs = study.samples * math.prod(len(v) for v in study.grid.values())
    with connect(args.scheduler, args.workers, runs) as client:
        run = montecarlo.run_study(study, client=client, batch_size=args.batch_size,
                                   csv=out / f"{study.name}_runs.csv",
                                   progress=not args.quiet)
    keys = list(study.grid)
    files = [out / f"{study.name}_runs.csv",
             write_rows_csv(run.summary, out / f"{study.name}_summary.csv")]
    if study.plot_x is not None:
        files.append(plots.probability_plot(run.summary, keys, study.plot_x,
                                            out / f"{study.name}_probabilities.png",
                                            title=study.description))
    if run.rows and study.histogram in run.rows[0]:
        files.append(histogram(study, run.rows, out))
    for path in files:
        print(f"wrote {path}")
    s = run.stats
    print(f"{s.runs} runs in {s.tasks} tasks ({s.batch_size} per task) on "
          f"{len(s.workers_used)} workers, {s.wall_time:.1f} s ({s.runs / s.wall_time:.2f} "
          f"runs/s); engine overhead {100 * s.overhead_fraction:.1f} %")
    for row in run.summary:
        where = ", ".join(f"{k.rsplit('.', 1)[-1]} = {row[k]}" for k in keys) or "all"
        probs = ", ".join(f"{c} {row[f'p_{c}']:.3f} [{row[f'p_{c}_low']:.3f}, "
                          f"{row[f'p_{c}_high']:.3f}]" for c in CLASSES if row[f"p_{c}"] > 0)
        print(f"{where}: {probs}; intercept error {row['final_intercept_error_mean']:+.4f} "
              f"+- {row['final_intercept_error_std']:.4f} rad")
    return 0


def histogram(study, rows, out: Path) -> Path:
    """``DIR/NAME_METRIC.png``: the histogram of the study's plots.histogram column over the
    runs at plots.x = plots.histogram_at (all runs without it)."""
    from cosim.studies import montecarlo_plots as plots

    at = study.histogram_at
    title = f"{study.name}: {study.histogram}"
    if at is not None:
        rows = [r for r in rows if r[study.plot_x] == at]
        title += f" at {study.plot_x.rsplit('.', 1)[-1]} = {at}"
    return plots.histogram_plot(rows, list(study.grid), study.plot_x, study.histogram,
                                out / f"{study.name}_{study.histogram}.png", title=title)


@reports_errors(PROG, interrupts=True)
def _run(args: argparse.Namespace) -> int:
    from cosim.engine.model import ScenarioError
    from cosim.studies import montecarlo

    if args.list:
        for name, text in montecarlo.shipped_studies().items():
            print(f"{name}: {text}")
        return 0
    if args.study is None:
        raise ArgError("give STUDY (a study file or a shipped name; --list shows them)")
    check_engine_options(args)
    for option, value, minimum in (("--samples", args.samples, 1), ("--seed", args.seed, 0)):
        if value is not None and value < minimum:
            raise ArgError(f"{option} {value}: allowed: an integer >= {minimum}")
    try:
        study = montecarlo.load_study(shipped_path(args.study, "study"), args.samples,
                                      args.seed)
        out = Path(args.output_dir)
        if study.kind == "critical-speed":
            return _critical_speed(study, out)
        return _cosimulation(study, args, out)
    except (montecarlo.StudyError, ScenarioError) as err:
        return fail(str(err), PROG)
    except ValueError as err:
        return fail(f"{args.study}: {err}", PROG)


def add_montecarlo_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``bikefmu montecarlo`` (module docstring)."""
    parser = subcommand(
        subparsers, "montecarlo",
        help=SUMMARIES["montecarlo"],
        usage="bikefmu montecarlo STUDY [--samples N] [--seed S] "
              "[--scheduler ADDRESS | --workers N] [--batch-size N] [--output-dir DIR] "
              "[--quiet]\n       bikefmu montecarlo --list",
        description="Samples random variables of a study file, runs them (co-simulations on "
                    "the sweep engine, or the critical-speed analysis) and writes the per-run "
                    "CSV, the summary CSV with Wilson 95 % intervals and the plots.")
    parser.add_argument("study", nargs="?", metavar="STUDY",
                        help="study file or shipped study name")
    parser.add_argument("--list", action="store_true", help="list the shipped studies")
    parser.add_argument("--samples", type=int, default=None, metavar="N",
                        help="samples (per grid point) instead of the file's")
    parser.add_argument("--seed", type=int, default=None, metavar="S",
                        help="study seed instead of the file's")
    add_engine_arguments(parser)
    parser.set_defaults(func=_run)
