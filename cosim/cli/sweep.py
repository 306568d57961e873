"""``bikefmu sweep``: parameter grids and latency maps of a co-simulation scenario.

Two forms::

    bikefmu sweep SCENARIO --set KEY=V1,V2,... [--set ...] [--scheduler ADDRESS | --workers N]
                  [--batch-size N] [--output-dir DIR] [--metric NAME]
    bikefmu sweep latency SCENARIO [--steps H1,H2,...] [--delays D1,D2,...] [--set KEY=V ...]
                  [--scheduler ADDRESS | --workers N] [--batch-size N] [--output-dir DIR]
                  [--critical-delay-omegas W1,W2,...]
                  [--start-at-equilibrium PERTURBATION | --start-from-scenario]

SCENARIO is a scenario file or the name of a shipped scenario (``scenarios/NAME.toml``; a
scenario file literally called ``latency`` is ``./latency``).  Each ``--set`` value is read as
a TOML value (number, boolean, quoted string) and taken as a plain string if it is not one;
commas separate the values of a grid key (commas inside brackets or quotes do not); a key may
be given once.

Both forms run on a Dask cluster (``cosim.studies.distributed``): the one whose scheduler is
at ``--scheduler`` (default: ``$BIKEFMU_SCHEDULER``), else an embedded local cluster of
``--workers`` processes (default: the number of CPUs); ``--batch-size`` runs per task.

Grid form: runs every combination of the ``--set`` values (``cosim.studies.run_grid``) and
writes ``DIR/NAME_sweep.csv`` (rows appended to ``NAME_sweep.csv.partial`` as they arrive, the
CSV written atomically at the end), one row per run (the override values, then the metrics of
``cosim.studies.metrics``); with exactly two keys of more than one value, also the heat map
``DIR/NAME_sweep_METRIC.png`` of ``--metric`` (default ``final_abs_theta``) over them (first
key on x).

Latency form (:mod:`cosim.studies.latency`): runs every (communication step h in ``--steps``,
delay in ``--delays`` on the plant -> controller ``theta_measured`` connection; seconds,
multiples of h) and compares each run with the sampled-data prediction of
``fmu_plant.analysis.sampled_loop`` (linearised about the scenario's equilibrium, parameters
from the components' start values; stable iff the spectral radius rho < 1, predicted growth
rate ln(rho) / h).  With no other option it asks the question the theory answers:

* the grid (``cosim.studies.default_grid``): steps 1, 2 and 4 times the scenario's step;
  delays 0, H, 2 H, ... (H the largest step) up to the first at or beyond 1.5 times the
  largest predicted critical delay of the steps, so every step has cells on both sides of its
  predicted boundary (``--steps``, ``--delays``: other values; the default delays need every
  step to divide the largest);
* the start: every run at the equilibrium the theory linearises about (plant theta0, delta0;
  for the modified law the controller's c0), lean perturbed by P rad (``--start-at-equilibrium
  P``; default half the servo's linear band over |c1|, at most 0.01 rad: 0.00524 rad for
  the shipped servo and c1 = -4); ``--start-from-scenario``: the scenario's start values
  instead (possibly far from the equilibrium, with a transient the run may not outlast);
* the observed class (``cosim.studies.growth``): the growth rate of the envelope of the lean
  error (and the modified law's intercept error) over the later half of the run, "stable" /
  "unstable" by its sign outside the margin ln(2) / (fitted span), "undecided" within it; a
  fall is unstable;
* near the boundary: the predicted rate within two margins of 0 at the run's nominal fitted
  span (half the run).

``--set KEY=V`` (one value each) overrides the scenario for every run.  Prints the grid and
the start, then writes ``DIR/NAME_latency.csv`` (one row per cell: step, delay, the run's
status and metrics, growth_rate, fit_span, rate_limited_fraction, observed, rho,
predicted_rate, predicted, near_boundary, agree) and ``DIR/NAME_latency.png`` (co-simulation
classes as markers, the predicted boundary rho = 1 as a contour), then the cells that agree
(in all, and away from the boundary) and the observed classes, and a note if cells spent more
than half of their steps at the servo's rate limit (which the theory does not have).  With
``--critical-delay-omegas``, also ``DIR/NAME_critical_delay.csv`` and ``.png``: the
predicted critical delay against omega0 for each step.

``--loop auto|python|compiled`` (both forms) picks the master's stepping loop of every run
(:func:`cosim.engine.master.simulate`; default auto).

A run that fails is a row with status "failed"; the exit status is still 0 (never with a
row missing).  Ctrl-C: exit status 130, the CSV holds every finished row (SIGTERM: 143,
SIGHUP: 129).  Exit status 1: a lost scheduler (the runs that never ran are "not run" rows) or
a file that cannot be written (one line).  Exit status 2: an unfinished sweep's journal
``NAME_sweep.csv.partial`` in the way (never overwritten; one line), bad
arguments or a bad scenario (one line on stderr).
"""


from __future__ import annotations

import argparse
import functools
import math
from pathlib import Path
from typing import TYPE_CHECKING

from cosim.cli.common import (
    SUMMARIES,
    ArgError,
    add_engine_arguments,
    check_engine_options,
    fail,
    once_each,
    parse_set,
    reports_errors,
    shipped_path,
    split_values,
    subcommand,
)

if TYPE_CHECKING:
    from cosim.studies import Loop

PROG = "bikefmu sweep"


def parse_floats(option: str, text: str, minimum: float, strict: bool) -> list[float]:
    """Comma-separated finite numbers >= ``minimum`` (> with ``strict``); ArgError."""
    try:
        values = [float(v) for v in split_values(text)]
    except ValueError:
        raise ArgError(f"{option} {text!r}: expected comma-separated numbers") from None
    for v in values:
        if not math.isfinite(v) or v < minimum or (strict and v == minimum):
            raise ArgError(f"{option}: {v!r} is not allowed; allowed: finite numbers "
                           f"{'>' if strict else '>='} {minimum:g}")
    if not values:
        raise ArgError(f"{option}: no values")
    return values


def _simulate(args: argparse.Namespace):
    """The runs' simulate: :func:`cosim.engine.master.simulate` with ``--loop`` (picklable);
    ArgError for an unknown loop."""
    from cosim.engine.master import LOOPS, simulate

    if args.loop not in LOOPS:
        raise ArgError(f"--loop {args.loop!r}: allowed: {', '.join(LOOPS)}")
    return functools.partial(simulate, loop=args.loop)


def _grid(args: argparse.Namespace) -> int:
    from cosim import studies
    from cosim.engine.model import ScenarioError
    from cosim.project import load_scenario

    for option, value in (("--steps", args.steps), ("--delays", args.delays),
                          ("--critical-delay-omegas", args.critical_delay_omegas),
                          ("--start-at-equilibrium", args.start_at_equilibrium)):
        if value is not None:
            raise ArgError(f"{option} belongs to 'bikefmu sweep latency'")
    if args.start_from_scenario:
        raise ArgError("--start-from-scenario belongs to 'bikefmu sweep latency'")
    if not args.sets:
        raise ArgError("give at least one --set KEY=V1,V2,...")
    grid = once_each(parse_set(text) for text in args.sets)
    args.metric = args.metric or "final_abs_theta"
    if args.metric not in studies.NUMERIC_METRICS:
        raise ArgError(f"--metric {args.metric!r}: allowed: "
                       f"{', '.join(studies.NUMERIC_METRICS)}")
    path = shipped_path(args.scenario)
    first = {k: v[0] for k, v in grid.items()}
    try:  # every value once (with the other keys' first values): bad keys/values exit 2
        load_scenario(path, first)
        for key, values in grid.items():
            for v in values[1:]:
                load_scenario(path, {**first, key: v})
    except ScenarioError as err:
        return fail(str(err), PROG)
    out = Path(args.output_dir)
    name = path.stem
    csv = out / f"{name}_sweep.csv"
    runs = math.prod(len(v) for v in grid.values())
    with studies.connect(args.scheduler, args.workers, runs) as client:
        rows = studies.run_grid(path, grid, progress=not args.quiet, client=client,
                                batch_size=args.batch_size, csv=csv, simulate=_simulate(args))
    print(f"wrote {csv}")
    varying = [k for k, v in grid.items() if len(v) > 1]
    if len(varying) == 2:
        png = studies.heatmap(rows, varying[0], varying[1], args.metric,
                              out / f"{name}_sweep_{args.metric}.png",
                              title=f"{name}: {args.metric}")
        print(f"wrote {png}")
    failed = sum(r["status"] != "ok" for r in rows)
    print(f"{len(rows)} runs, {failed} failed")
    return 0


def _latency_fixed(args: argparse.Namespace) -> dict:
    """The overrides of the latency form: ``--set KEY=V``, one value each, each key once."""
    fixed = once_each(parse_set(text) for text in args.sets)
    for key, values in fixed.items():
        if len(values) != 1:
            raise ArgError(f"--set {key}: one value in 'sweep latency' (the grid is "
                           "--steps x --delays)")
    return {key: values[0] for key, values in fixed.items()}


#: the longest loop delay of the latency theory, in communication steps (its transition matrix
#: has a row per delayed sample)
MAX_DELAY_STEPS = 2000


def _check_latency_scenario(path: Path, fixed: dict, steps: list[float] | None,
                            delays: list[float] | None) -> tuple[Loop, list[float], list[float]]:
    """(the loop of the scenario, :func:`cosim.studies.loop_parameters`; the steps; the
    delays), the default grid where not given (:func:`cosim.studies.default_grid`, about the
    start the runs use: ``fixed``); ScenarioError, ValueError or ArgError if a run of the
    grid cannot be made."""
    from cosim import studies
    from cosim.project import load_scenario

    base = load_scenario(path, fixed)
    studies.measured_lean_connection(path, base)
    params = studies.loop_parameters(base)
    studies.equilibrium_lean(params)
    steps = studies.default_steps(base) if steps is None else steps
    for h in steps:
        load_scenario(path, {**fixed, "experiment.step": h})
    if delays is None:
        try:
            delays = studies.default_delays(path, steps, fixed)
        except ValueError as err:
            raise ArgError(f"--delays: no default: {err}") from None
    span = base.experiment.stop - base.experiment.start
    for h in steps:
        for tau in delays:
            n = round(tau / h)
            if abs(n * h - tau) > 1e-9 * max(tau, h):
                raise ArgError(f"--delays {tau!r} is not a multiple of the step {h!r}")
            if n > MAX_DELAY_STEPS or tau >= span:
                raise ArgError(f"--delays {tau!r}: {n} steps of {h!r} s; allowed: at most "
                               f"{MAX_DELAY_STEPS} steps and less than the run ({span!r} s)")
    return params, steps, delays


def _critical_delays(name: str, out: Path, params: Loop, omegas: list[float],
                     steps: list[float], extra: dict[float, int]) -> None:
    """Write and name ``NAME_critical_delay.csv`` and ``.png``."""
    from cosim import studies

    curves = {h: studies.critical_delays(params, omegas, h, extra[h]) for h in steps}
    crows = [{"omega0": w, **{f"critical_delay_h{h!r}": float(curves[h][i]) for h in steps}}
             for i, w in enumerate(omegas)]
    print(f"wrote {studies.write_rows_csv(crows, out / f'{name}_critical_delay.csv')}")
    png = studies.critical_delay_plot(omegas, curves, out / f"{name}_critical_delay.png",
                                      title=f"{name}: predicted critical delay of the "
                                            "theta_measured connection")
    print(f"wrote {png}")


def _start(args: argparse.Namespace, params: Loop) -> tuple[float | None, str]:
    """(the perturbation of the runs' start, None for the scenario's start; its description)
    from ``--start-at-equilibrium`` and ``--start-from-scenario``."""
    from cosim import studies

    p = args.start_at_equilibrium
    if args.start_from_scenario:
        return None, "the scenario's start values"
    p = studies.default_perturbation(params) if p is None else p
    theta, delta, intercept = studies.equilibrium(params)
    what = (f"the equilibrium (theta {theta:.4g}, delta {delta:.4g}"
            + (f", intercept {intercept:.4g}" if params.law.law == "modified" else "")
            + f" rad), lean perturbed by {p:.3g} rad")
    return p, what


def _summary(rows: list[dict]) -> list[str]:
    """The lines that close a latency sweep: the cells agreeing with the prediction, away from
    and near its boundary, the observed classes, the cells at the rate limit."""
    from cosim.rate_limit import MOST_OF_THE_RUN

    agree = sum(r["agree"] for r in rows)
    away = [r for r in rows if not r["near_boundary"]]
    classes = {c: sum(r["observed"] == c for r in rows)
               for c in ("stable", "unstable", "undecided", "failed")}
    lines = [f"{len(rows)} cells: co-simulation agrees with the prediction in {agree}; "
             f"{sum(r['agree'] for r in away)}/{len(away)} away from the predicted boundary; "
             "observed " + ", ".join(f"{n} {c}" for c, n in classes.items() if n)]
    limited = [r for r in rows if r.get("rate_limited_fraction", 0.0) > MOST_OF_THE_RUN]
    if limited:
        lines.append(f"note: in {len(limited)} cells the servo was at its steer rate limit in "
                     f"more than {MOST_OF_THE_RUN:.0%} of the steps (the theory has no rate "
                     "limit; column rate_limited_fraction)")
    return lines


def _latency(args: argparse.Namespace) -> int:
    from cosim import studies
    from cosim.engine.model import ScenarioError
    from cosim.project import load_scenario
    from cosim.studies.distributed import SchedulerLost

    if args.metric is not None:
        raise ArgError("--metric belongs to the grid form 'bikefmu sweep SCENARIO'")
    p = args.start_at_equilibrium
    if p is not None and args.start_from_scenario:
        raise ArgError("--start-at-equilibrium and --start-from-scenario exclude each other")
    if p is not None and not (math.isfinite(p) and 0.0 < abs(p) < 0.5):
        raise ArgError(f"--start-at-equilibrium {p!r}: allowed: 0 < |PERTURBATION| < 0.5 rad")
    steps = (parse_floats("--steps", args.steps, 0.0, strict=True)
             if args.steps is not None else None)
    delays = (parse_floats("--delays", args.delays, 0.0, strict=False)
              if args.delays is not None else None)
    omegas = (parse_floats("--critical-delay-omegas", args.critical_delay_omegas, 0.0, True)
              if args.critical_delay_omegas is not None else None)
    fixed = _latency_fixed(args)
    path = shipped_path(args.scenario)
    try:
        base = load_scenario(path, fixed)
        params = studies.loop_parameters(base)
        perturbation, start = _start(args, params)
        start_overrides = ({} if perturbation is None else
                           studies.equilibrium_start(base, params, perturbation))
        params, steps, delays = _check_latency_scenario(path, {**fixed, **start_overrides},
                                                        steps, delays)
    except ScenarioError as err:
        return fail(str(err), PROG)
    except ValueError as err:
        return fail(f"{path}: {err}", PROG)
    print(f"grid: steps {', '.join(f'{h:g}' for h in steps)} s x delays "
          f"{', '.join(f'{tau:g}' for tau in delays)} s; start: {start}")
    out = Path(args.output_dir)
    name = path.stem
    csv = out / f"{name}_latency.csv"
    try:
        with studies.connect(args.scheduler, args.workers, len(steps) * len(delays)) as client:
            rows, info = studies.latency_sweep(path, steps, delays, fixed=fixed,
                                               progress=not args.quiet,
                                               perturbation=perturbation,
                                               from_scenario=args.start_from_scenario,
                                               client=client, batch_size=args.batch_size,
                                               simulate=_simulate(args))
    except (studies.SweepInterrupted, SchedulerLost) as exc:
        exc.csv = studies.write_rows_csv(exc.rows, csv)
        raise
    print(f"wrote {studies.write_rows_csv(rows, csv)}")
    png = studies.latency_plot(rows, info, out / f"{name}_latency.png",
                               title=f"{name}: co-simulation vs sampled-data prediction")
    print(f"wrote {png}")
    for line in _summary(rows):
        print(line)
    if omegas is not None:
        _critical_delays(name, out, params, omegas, steps, info["extra_delay_steps"])
    return 0


@reports_errors(PROG, interrupts=True)
def _run(args: argparse.Namespace) -> int:
    check_engine_options(args)
    if args.target == "latency":
        if args.scenario is None:
            raise ArgError("'sweep latency' needs SCENARIO")
        return _latency(args)
    if args.scenario is not None:
        raise ArgError(f"unexpected argument {args.scenario!r} after SCENARIO "
                       f"{args.target!r}")
    args.scenario = args.target
    return _grid(args)


def add_sweep_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``bikefmu sweep`` (module docstring)."""
    parser = subcommand(
        subparsers, "sweep", help=SUMMARIES["sweep"],
        usage="bikefmu sweep SCENARIO --set KEY=V1,V2,... [--set ...] "
              "[--scheduler ADDRESS | --workers N] [--batch-size N] [--output-dir DIR] "
              "[--metric NAME]\n"
              "       bikefmu sweep latency SCENARIO [--steps H1,H2,...] [--delays D1,D2,...] "
              "[--set KEY=V ...] [--scheduler ADDRESS | --workers N] [--batch-size N] "
              "[--output-dir DIR] [--critical-delay-omegas W1,W2,...] "
              "[--start-at-equilibrium P | --start-from-scenario]",
        description="Grid form: every combination of the --set values; writes "
                    "DIR/NAME_sweep.csv and, for two varying keys, a heat map of --metric. "
                    "Latency form: co-simulated stability over (communication step, delay of "
                    "the plant -> controller theta_measured connection) against the "
                    "sampled-data prediction; writes DIR/NAME_latency.csv and .png. "
                    "Exit status 2 on bad arguments.")
    parser.add_argument("target", metavar="SCENARIO | latency",
                        help="scenario file or shipped name; 'latency' selects the latency form")
    parser.add_argument("scenario", nargs="?", metavar="SCENARIO",
                        help="the scenario of the latency form")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=V1,V2,...",
                        dest="sets", help="override KEY (dotted scenario key, each key "
                        "once); the grid form sweeps the comma-separated values, the latency "
                        "form takes one")
    add_engine_arguments(parser)
    parser.add_argument("--metric", default=None, metavar="NAME",
                        help="heat-map metric of the grid form (default final_abs_theta; one "
                             "of " + ", ".join(_numeric_metrics()) + ")")
    parser.add_argument("--steps", default=None, metavar="H1,H2,...",
                        help="latency form: communication steps (s; default: 1, 2 and 4 "
                             "times the scenario's step)")
    parser.add_argument("--delays", default=None, metavar="D1,D2,...",
                        help="latency form: delays of the theta_measured connection (s; "
                             "default: multiples of the largest step up to 1.5 times the "
                             "largest predicted critical delay)")
    parser.add_argument("--critical-delay-omegas", default=None, metavar="W1,W2,...",
                        help="latency form: also plot the predicted critical delay against "
                             "these rear-wheel speeds (rad/s)")
    parser.add_argument("--start-at-equilibrium", type=float, default=None,
                        metavar="PERTURBATION",
                        help="latency form: start each run at the equilibrium the theory "
                             "linearises about, lean perturbed by PERTURBATION rad (default: "
                             "half the servo's linear band over |c1|, at most 0.01 rad)")
    parser.add_argument("--start-from-scenario", action="store_true",
                        help="latency form: start each run at the scenario's own start "
                             "values instead of the equilibrium")
    parser.add_argument("--loop", default="auto", metavar="auto|python|compiled",
                        help="the master's stepping loop of every run (bikefmu run --loop)")
    parser.set_defaults(func=_run)


def _numeric_metrics():
    from cosim.studies.metrics import NUMERIC_METRICS
    return NUMERIC_METRICS
