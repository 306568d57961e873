"""``bikefmu sweep``: parameter grids and latency maps of a co-simulation scenario.

Two forms::

    bikefmu sweep SCENARIO --set KEY=V1,V2,... [--set ...] [--scheduler ADDRESS | --workers N]
                  [--batch-size N] [--output-dir DIR] [--metric NAME]
    bikefmu sweep latency SCENARIO --steps H1,H2,... --delays D1,D2,... [--set KEY=V ...]
                  [--scheduler ADDRESS | --workers N] [--batch-size N] [--output-dir DIR]
                  [--critical-delay-omegas W1,W2,...] [--start-at-equilibrium PERTURBATION]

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

Latency form: runs every (communication step h in ``--steps``, delay in ``--delays`` on the
plant -> controller ``theta_measured`` connection; seconds, multiples of h), classifies each
run with ``cosim.studies.classify`` (failed or fallen: unstable; else the sign of the lean
envelope's rate about the equilibrium lean; without 3 peaks, whether |theta - equilibrium|
grew over the run), and compares with the sampled-data prediction of
``fmu_plant.analysis.sampled_loop`` (linearised about the scenario's equilibrium, parameters from the components' start values;
stable iff the spectral radius rho < 1).  ``--set KEY=V`` (one value each) overrides the
scenario for every run; ``--start-at-equilibrium P`` starts every run at the equilibrium the
theory linearises about (plant theta0, delta0; for the modified law the controller's c0), lean
perturbed by P rad, so that the runs test the linearised question (by default they start at
the scenario's start values, possibly far from that equilibrium).  Writes
``DIR/NAME_latency.csv`` (one row per cell) and ``DIR/NAME_latency.png`` (co-simulation
classes as markers, the predicted boundary rho = 1 as a contour); with ``--critical-delay-omegas``, also ``DIR/NAME_critical_delay.csv`` and
``.png``: the predicted critical delay against omega0 for each step.  The theory has no steer
rate limit: set ``components.plant.start.steer_rate_limit`` large for a like-for-like map.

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
import sys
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


def _check_latency_scenario(path: Path, fixed: dict, steps: list[float],
                            delays: list[float]) -> Loop:
    """The loop of the scenario (:func:`cosim.studies.loop_parameters`); ScenarioError,
    ValueError or ArgError if a run of the grid cannot be made."""
    from cosim import studies
    from cosim.project import load_scenario

    base = load_scenario(path, fixed)
    studies.measured_lean_connection(path, base)
    span = base.experiment.stop - base.experiment.start
    for h in steps:
        for tau in delays:
            n = round(tau / h)
            if abs(n * h - tau) > 1e-9 * max(tau, h):
                raise ArgError(f"--delays {tau!r} is not a multiple of the step {h!r}")
            if n > MAX_DELAY_STEPS or tau >= span:
                raise ArgError(f"--delays {tau!r}: {n} steps of {h!r} s; allowed: at most "
                               f"{MAX_DELAY_STEPS} steps and less than the run ({span!r} s)")
        load_scenario(path, {**fixed, "experiment.step": h})
    params = studies.loop_parameters(base)
    studies.equilibrium_lean(params)
    return params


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


def _latency(args: argparse.Namespace) -> int:
    from cosim import studies
    from cosim.engine.model import ScenarioError
    from cosim.studies.distributed import SchedulerLost

    if args.steps is None or args.delays is None:
        raise ArgError("'sweep latency' needs --steps H1,H2,... and --delays D1,D2,...")
    if args.metric is not None:
        raise ArgError("--metric belongs to the grid form 'bikefmu sweep SCENARIO'")
    p = args.start_at_equilibrium
    if p is not None and not (math.isfinite(p) and 0.0 < abs(p) < 0.5):
        raise ArgError(f"--start-at-equilibrium {p!r}: allowed: 0 < |PERTURBATION| < 0.5 rad")
    steps = parse_floats("--steps", args.steps, 0.0, strict=True)
    delays = parse_floats("--delays", args.delays, 0.0, strict=False)
    omegas = (parse_floats("--critical-delay-omegas", args.critical_delay_omegas, 0.0, True)
              if args.critical_delay_omegas is not None else None)
    fixed = _latency_fixed(args)
    path = shipped_path(args.scenario)
    try:
        params = _check_latency_scenario(path, fixed, steps, delays)
    except ScenarioError as err:
        return fail(str(err), PROG)
    except ValueError as err:
        return fail(f"{path}: {err}", PROG)
    if params.servo.rate_limit < 1e3:
        print(f"note: the plant's steer_rate_limit is {params.servo.rate_limit:g} rad/s; the "
              "prediction assumes none", file=sys.stderr)
    out = Path(args.output_dir)
    name = path.stem
    csv = out / f"{name}_latency.csv"
    try:
        with studies.connect(args.scheduler, args.workers, len(steps) * len(delays)) as client:
            rows, info = studies.latency_sweep(path, steps, delays, fixed=fixed,
                                               progress=not args.quiet,
                                               perturbation=args.start_at_equilibrium,
                                               client=client, batch_size=args.batch_size,
                                               simulate=_simulate(args))
    except (studies.SweepInterrupted, SchedulerLost) as exc:
        exc.csv = studies.write_rows_csv(exc.rows, csv)
        raise
    print(f"wrote {studies.write_rows_csv(rows, csv)}")
    png = studies.latency_plot(rows, info, out / f"{name}_latency.png",
                               title=f"{name}: co-simulation vs sampled-data prediction")
    print(f"wrote {png}")
    agree = sum(r["agree"] for r in rows)
    away = [r for r in rows if not r["near_boundary"]]
    print(f"{len(rows)} cells: co-simulation agrees with the prediction in {agree}; "
          f"{sum(r['agree'] for r in away)}/{len(away)} away from the predicted boundary; "
          f"{sum(r['status'] != 'ok' for r in rows)} runs failed")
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
              "       bikefmu sweep latency SCENARIO --steps H1,H2,... --delays D1,D2,... "
              "[--set KEY=V ...] [--scheduler ADDRESS | --workers N] [--batch-size N] "
              "[--output-dir DIR] [--critical-delay-omegas W1,W2,...] "
              "[--start-at-equilibrium P]",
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
                        help="latency form: communication steps (s)")
    parser.add_argument("--delays", default=None, metavar="D1,D2,...",
                        help="latency form: delays of the theta_measured connection (s)")
    parser.add_argument("--critical-delay-omegas", default=None, metavar="W1,W2,...",
                        help="latency form: also plot the predicted critical delay against "
                             "these rear-wheel speeds (rad/s)")
    parser.add_argument("--start-at-equilibrium", type=float, default=None,
                        metavar="PERTURBATION",
                        help="latency form: start each run at the equilibrium the theory "
                             "linearises about, lean perturbed by PERTURBATION rad (default: "
                             "the scenario's start values)")
    parser.add_argument("--loop", default="auto", metavar="auto|python|compiled",
                        help="the master's stepping loop of every run (bikefmu run --loop)")
    parser.set_defaults(func=_run)


def _numeric_metrics():
    from cosim.studies.metrics import NUMERIC_METRICS
    return NUMERIC_METRICS
