"""``bikefmu sweep``: parameter grids and latency maps of a co-simulation scenario.

Two forms::

    bikefmu sweep SCENARIO --set KEY=V1,V2,... [--set ...] [--workers N] [--output-dir DIR]
                  [--metric NAME]
    bikefmu sweep latency SCENARIO --steps H1,H2,... --delays D1,D2,... [--set KEY=V ...]
                  [--workers N] [--output-dir DIR] [--critical-delay-omegas W1,W2,...]
                  [--start-at-equilibrium PERTURBATION]

SCENARIO is a scenario file or the name of a shipped scenario (``scenarios/NAME.toml``; a
scenario file literally called ``latency`` is ``./latency``).  Each ``--set`` value is read as
a TOML value (number, boolean, quoted string) and taken as a plain string if it is not one;
commas separate the values of a grid key (commas inside brackets or quotes do not).

Grid form: runs every combination of the ``--set`` values (``cosim.sweep.run_grid``, in
``--workers`` processes, default: the number of CPUs) and writes ``DIR/NAME_sweep.csv``, one
row per run (the override values, then the metrics of ``cosim.sweep.metrics``); with exactly
two keys of more than one value, also the heat map ``DIR/NAME_sweep_METRIC.png`` of
``--metric`` (default ``final_abs_theta``) over them (first key on x).

Latency form: runs every (communication step h in ``--steps``, delay in ``--delays`` on the
plant -> controller ``theta_measured`` connection; seconds, multiples of h), classifies each
run with ``cosim.sweep.classify`` (failed or fallen: unstable; else the sign of the lean
envelope's rate about the equilibrium lean; without 3 peaks, whether |theta - equilibrium|
grew over the run), and compares with the sampled-data prediction of ``fmu_plant.sampled_loop``
(linearised about the scenario's equilibrium, parameters from the components' start values;
stable iff the spectral radius rho < 1).  ``--set KEY=V`` (one value each) overrides the
scenario for every run; ``--start-at-equilibrium P`` starts every run at the equilibrium the
theory linearises about (plant theta0, delta0; for the modified law the controller's c0), lean
perturbed by P rad, so that the runs test the linearised question (by default they start at
the scenario's start values, possibly far from that equilibrium).  Writes ``DIR/NAME_latency.csv`` (one row per cell) and
``DIR/NAME_latency.png`` (co-simulation classes as markers, the predicted boundary rho = 1 as
a contour); with ``--critical-delay-omegas``, also ``DIR/NAME_critical_delay.csv`` and
``.png``: the predicted critical delay against omega0 for each step.  The theory has no steer
rate limit: set ``components.plant.start.steer_rate_limit`` large for a like-for-like map.

A run that fails is a row with status "failed"; the exit status is still 0.  Exit status 2:
bad arguments or a bad scenario (one line on stderr).
"""

from __future__ import annotations

import argparse
import math
import sys
import tomllib
from pathlib import Path


class _ArgError(Exception):
    pass


def parse_value(text: str):
    """A ``--set`` value: a TOML value if it parses as one, else the plain string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def split_values(text: str) -> list[str]:
    """Split at commas outside brackets and quotes."""
    parts, depth, quote, cur = [], 0, None, []
    for ch in text:
        if quote:
            quote = None if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append("".join(cur))
            cur = []
            continue
        cur.append(ch)
    parts.append("".join(cur))
    return [p.strip() for p in parts]


def parse_set(text: str) -> tuple[str, list]:
    """``KEY=V1,V2,...`` -> (key, [values])."""
    key, sep, values = text.partition("=")
    key = key.strip()
    if not sep or not key or not values.strip():
        raise _ArgError(f"--set {text!r}: expected KEY=V1,V2,...")
    parsed = [parse_value(v) for v in split_values(values)]
    if any(v == "" for v in parsed):
        raise _ArgError(f"--set {text!r}: empty value")
    return key, parsed


def parse_floats(option: str, text: str, minimum: float, strict: bool) -> list[float]:
    try:
        values = [float(v) for v in split_values(text)]
    except ValueError:
        raise _ArgError(f"{option} {text!r}: expected comma-separated numbers") from None
    for v in values:
        if not math.isfinite(v) or v < minimum or (strict and v == minimum):
            raise _ArgError(f"{option}: {v!r} is not allowed; allowed: finite numbers "
                            f"{'>' if strict else '>='} {minimum:g}")
    if not values:
        raise _ArgError(f"{option}: no values")
    return values



def _fail(message: str) -> int:
    print(" ".join(f"bikefmu sweep: error: {message}".split()), file=sys.stderr)
    return 2


def _grid(args: argparse.Namespace) -> int:
    from cosim import sweep
    from cosim.scenario import ScenarioError, load_scenario, resolve_scenario

    for option, value in (("--steps", args.steps), ("--delays", args.delays),
                          ("--critical-delay-omegas", args.critical_delay_omegas),
                          ("--start-at-equilibrium", args.start_at_equilibrium)):
        if value is not None:
            raise _ArgError(f"{option} belongs to 'bikefmu sweep latency'")
    if not args.sets:
        raise _ArgError("give at least one --set KEY=V1,V2,...")
    grid: dict[str, list] = {}
    for text in args.sets:
        key, values = parse_set(text)
        if key in grid:
            raise _ArgError(f"--set {key}: given twice")
        grid[key] = values
    args.metric = args.metric or "final_abs_theta"
    if args.metric not in sweep.NUMERIC_METRICS:
        raise _ArgError(f"--metric {args.metric!r}: allowed: "
                        f"{', '.join(sweep.NUMERIC_METRICS)}")
    path = resolve_scenario(args.scenario)
    first = {k: v[0] for k, v in grid.items()}
    try:  # every value once (with the other keys' first values): bad keys/values exit 2
        load_scenario(path, first)
        for key, values in grid.items():
            for v in values[1:]:
                load_scenario(path, {**first, key: v})
    except ScenarioError as err:
        return _fail(str(err))
    rows = sweep.run_grid(path, grid, args.workers, progress=not args.quiet)
    out = Path(args.output_dir)
    name = path.stem
    csv = sweep.write_rows_csv(rows, out / f"{name}_sweep.csv")
    print(f"wrote {csv}")
    varying = [k for k, v in grid.items() if len(v) > 1]
    if len(varying) == 2:
        png = sweep.heatmap(rows, varying[0], varying[1], args.metric,
                            out / f"{name}_sweep_{args.metric}.png", title=f"{name}: "
                            f"{args.metric}")
        print(f"wrote {png}")
    failed = sum(r["status"] != "ok" for r in rows)
    print(f"{len(rows)} runs, {failed} failed")
    return 0


def _latency(args: argparse.Namespace) -> int:
    from cosim import sweep
    from cosim.scenario import ScenarioError, load_scenario, resolve_scenario

    if args.steps is None or args.delays is None:
        raise _ArgError("'sweep latency' needs --steps H1,H2,... and --delays D1,D2,...")
    if args.metric is not None:
        raise _ArgError("--metric belongs to the grid form 'bikefmu sweep SCENARIO'")
    p = args.start_at_equilibrium
    if p is not None and not (math.isfinite(p) and 0.0 < abs(p) < 0.5):
        raise _ArgError(f"--start-at-equilibrium {p!r}: allowed: 0 < |PERTURBATION| < 0.5 rad")
    steps = parse_floats("--steps", args.steps, 0.0, strict=True)
    delays = parse_floats("--delays", args.delays, 0.0, strict=False)
    omegas = (parse_floats("--critical-delay-omegas", args.critical_delay_omegas, 0.0, True)
              if args.critical_delay_omegas is not None else None)
    fixed = {}
    for text in args.sets:
        key, values = parse_set(text)
        if len(values) != 1:
            raise _ArgError(f"--set {key}: one value in 'sweep latency' (the grid is "
                            "--steps x --delays)")
        fixed[key] = values[0]
    path = resolve_scenario(args.scenario)
    try:
        base = load_scenario(path, fixed)
        _, key = sweep.measured_lean_connection(path, base)
        for h in steps:
            for tau in delays:
                n = round(tau / h)
                if abs(n * h - tau) > 1e-9 * max(tau, h):
                    raise _ArgError(f"--delays {tau!r} is not a multiple of the step {h!r}")
            load_scenario(path, {**fixed, "experiment.step": h})
        params = sweep.loop_parameters(base)
        sweep.equilibrium_lean(params)
    except ScenarioError as err:
        return _fail(str(err))
    except ValueError as err:
        return _fail(f"{path}: {err}")
    if params["rate_limit"] < 1e3:
        print(f"note: the plant's steer_rate_limit is {params['rate_limit']:g} rad/s; the "
              "prediction assumes none", file=sys.stderr)
    rows, info = sweep.latency_sweep(path, steps, delays, args.workers, fixed,
                                     progress=not args.quiet,
                                     perturbation=args.start_at_equilibrium)
    out = Path(args.output_dir)
    name = path.stem
    csv = sweep.write_rows_csv(rows, out / f"{name}_latency.csv")
    png = sweep.latency_plot(rows, info, out / f"{name}_latency.png",
                             title=f"{name}: co-simulation vs sampled-data prediction")
    print(f"wrote {csv}")
    print(f"wrote {png}")
    agree = sum(r["agree"] for r in rows)
    away = [r for r in rows if not r["near_boundary"]]
    print(f"{len(rows)} cells: co-simulation agrees with the prediction in {agree}; "
          f"{sum(r['agree'] for r in away)}/{len(away)} away from the predicted boundary; "
          f"{sum(r['status'] != 'ok' for r in rows)} runs failed")
    if omegas is not None:
        curves = {h: sweep.critical_delays(params, omegas, h, info["extra_delay_steps"][h])
                  for h in steps}
        crows = [{"omega0": w, **{f"critical_delay_h{h!r}": float(curves[h][i])
                                  for h in steps}} for i, w in enumerate(omegas)]
        ccsv = sweep.write_rows_csv(crows, out / f"{name}_critical_delay.csv")
        cpng = sweep.critical_delay_plot(omegas, curves, out / f"{name}_critical_delay.png",
                                         title=f"{name}: predicted critical delay of the "
                                               "theta_measured connection")
        print(f"wrote {ccsv}")
        print(f"wrote {cpng}")
    return 0


def _run(args: argparse.Namespace) -> int:
    try:
        if args.workers is not None and args.workers < 1:
            raise _ArgError(f"--workers {args.workers}: allowed: an integer >= 1")
        if args.target == "latency":
            if args.scenario is None:
                raise _ArgError("'sweep latency' needs SCENARIO")
            return _latency(args)
        if args.scenario is not None:
            raise _ArgError(f"unexpected argument {args.scenario!r} after SCENARIO "
                            f"{args.target!r}")
        args.scenario = args.target
        return _grid(args)
    except _ArgError as err:
        return _fail(str(err))


def _one_line_error(message: str):
    sys.exit(_fail(message))


def add_sweep_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``bikefmu sweep`` (module docstring)."""
    parser = subparsers.add_parser(
        "sweep", help="run a scenario over a grid of overrides, or map its stability over "
        "(step, delay) against the sampled-data theory",
        usage="bikefmu sweep SCENARIO --set KEY=V1,V2,... [--set ...] [--workers N] "
              "[--output-dir DIR] [--metric NAME]\n"
              "       bikefmu sweep latency SCENARIO --steps H1,H2,... --delays D1,D2,... "
              "[--set KEY=V ...] [--workers N] [--output-dir DIR] "
              "[--critical-delay-omegas W1,W2,...] [--start-at-equilibrium P]",
        description="Grid form: every combination of the --set values; writes "
                    "DIR/NAME_sweep.csv and, for two varying keys, a heat map of --metric. "
                    "Latency form: co-simulated stability over (communication step, delay of "
                    "the plant -> controller theta_measured connection) against the "
                    "sampled-data prediction; writes DIR/NAME_latency.csv and .png. "
                    "Exit status 2 on bad arguments.")
    parser.error = _one_line_error  # one line on stderr, exit status 2
    parse_known = parser.parse_known_args

    def parse_known_args(args=None, namespace=None):
        ns, extras = parse_known(args, namespace)
        if extras:
            _one_line_error(f"unrecognized arguments: {' '.join(extras)}")
        return ns, extras

    parser.parse_known_args = parse_known_args
    parser.add_argument("target", metavar="SCENARIO | latency",
                        help="scenario file or shipped name; 'latency' selects the latency form")
    parser.add_argument("scenario", nargs="?", metavar="SCENARIO",
                        help="the scenario of the latency form")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=V1,V2,...",
                        dest="sets", help="override KEY (dotted scenario key); the grid form "
                        "sweeps the comma-separated values, the latency form takes one")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="worker processes (default: the number of CPUs)")
    parser.add_argument("--output-dir", default=".", metavar="DIR",
                        help="where the CSV and PNG files go (default: .)")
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
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=_run)


def _numeric_metrics():
    from cosim.sweep import NUMERIC_METRICS
    return NUMERIC_METRICS
