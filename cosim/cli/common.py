"""What every ``bikefmu`` subcommand shares: one-line errors (exit status 2), ``--set`` and the
cluster options of the commands that run on the sweep engine.

Every error of a subcommand is one line on stderr, ``PROG: error: MESSAGE`` (whitespace
collapsed), with exit status 2: argparse's own errors (:func:`subcommand` parsers) and the
handlers' (:func:`fail`, :class:`ArgError`).

``bikefmu sweep`` and ``bikefmu montecarlo`` take ``--scheduler ADDRESS`` (default:
``$BIKEFMU_SCHEDULER``) or ``--workers N`` (not both) and ``--batch-size N``
(:func:`add_engine_arguments`, :func:`check_engine_options`); a Ctrl-C exits with status 130
(INTERRUPTED) and a line saying how many finished rows were written (:func:`interrupted`);
SIGTERM and SIGHUP do the same with status 128 + the signal's number (143, 129).  A result file
that cannot be written (a full disk) is one line and status 1, as for ``bikefmu run``, and so
is a lost scheduler (the runs that had not finished are written as "not run" rows); the
journal of an unfinished sweep in the way is one line and status 2.

``--set KEY=VALUE`` overrides a scenario field by its dotted key; VALUE is read as a TOML
value (number, boolean, quoted string, array) and taken as a plain string if it is not one.
A key may be given once per command: a second ``--set`` of the same key is an error naming it.
"""

from __future__ import annotations

import argparse
import contextlib
import difflib
import functools
import os
import re
import signal
import sys
import threading
import tomllib
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from fmukit.errors import BikefmuError

#: exit status after Ctrl-C (128 + SIGINT)
INTERRUPTED = 130

#: subcommand -> (its module in this package, the one-line summary of ``bikefmu --help``); a
#: module is imported only when its subcommand runs (:func:`cosim.cli.build_parser`)
SUMMARIES = {
    "params": "show or check bicycle parameter sets",
    "analyze": "stability analysis (critical speed, equilibria, regions, ...)",
    "build": "build BicyclePlant.fmu and SteeringController.fmu",
    "run": "run a co-simulation scenario (TOML)",
    "sweep": "run a scenario over a grid of overrides, or map its stability over (step, "
             "delay) against the sampled-data theory",
    "montecarlo": "run a Monte-Carlo study (random parameters, outcome probabilities)",
    "export": "export a scenario (SSP, OSP) or the plant (Modelica)",
    "plot": "plot variables of a run's result file (CSV and its JSON sidecar)",
}


class ArgError(BikefmuError):
    """A bad command-line argument (one line, exit status 2)."""


def fail(message: str, prog: str | None = None) -> int:
    """Print ``PROG: error: MESSAGE`` (``MESSAGE`` alone without prog) as one line on stderr
    and return the exit status 2."""
    text = f"{prog}: error: {message}" if prog else str(message)
    print(" ".join(text.split()), file=sys.stderr)
    return 2


@contextlib.contextmanager
def _stop_signals_interrupt(caught: list[int]):
    """SIGTERM and SIGHUP raise KeyboardInterrupt as SIGINT does (main thread only), their
    number appended to ``caught``; the previous handlers are restored on exit."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, _frame):
        caught.append(signum)
        raise KeyboardInterrupt(signal.Signals(signum).name)
    old = {s: signal.signal(s, handler) for s in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def computation_error(err: Exception) -> str:
    """The one line of an exception of a computation: a missing module says the command is
    not available, an overflow that the inputs are too large, a bad value (ValueError,
    ArithmeticError, OSError) its message, anything else its type and message."""
    if isinstance(err, ImportError):
        return f"this analysis is not available ({err})"
    if isinstance(err, OverflowError):
        return "a value is too large: the computation overflows (use smaller inputs)"
    if isinstance(err, ValueError | ArithmeticError | OSError):
        return str(err) or type(err).__name__
    return f"{type(err).__name__}: {err}"


def reports_errors(prog: str | None, interrupts: bool = False,
                   computation: bool = False) -> Callable:
    """Decorator of a handler: an ArgError it raises is printed by :func:`fail` (prefix
    ``prog``) and the handler returns 2, and so does an UnfinishedJournal; a WriteError or
    SchedulerLost is one line and 1; with ``interrupts``, a KeyboardInterrupt, SIGTERM or
    SIGHUP is reported by :func:`interrupted` and the handler returns 128 + the signal's
    number.  With ``computation`` (the analyses, whose errors are the computation's), any
    other exception is one line and 2 too (:func:`computation_error`)."""

    def decorate(handler: Callable[[argparse.Namespace], int]):
        @functools.wraps(handler)
        def run(args: argparse.Namespace) -> int:
            caught: list[int] = []
            try:
                if not interrupts:
                    return handler(args)
                with _stop_signals_interrupt(caught):
                    return handler(args)
            except ArgError as err:
                return fail(str(err), prog)
            except KeyboardInterrupt as exc:
                if not interrupts:
                    raise
                return interrupted(str(prog), exc, caught[0] if caught else signal.SIGINT)
            except Exception as err:
                status = _result_error_status(err, prog)
                if status is not None:
                    return status
                if not computation:
                    raise
                return fail(computation_error(err), prog)
        return run
    return decorate


def _result_error_status(err: Exception, prog: str | None) -> int | None:
    """Report a result-file or cluster error on one line and return its exit status (2 for an
    UnfinishedJournal, 1 for a WriteError or SchedulerLost); None for any other error.  The
    classes are imported here, on the error path, so that no command pays for importing the
    studies at start-up."""
    if not isinstance(err, BikefmuError):
        return None
    from cosim.engine.files import WriteError
    from cosim.studies.distributed import SchedulerLost
    from cosim.studies.rows import UnfinishedJournal

    if isinstance(err, UnfinishedJournal):
        return fail(str(err), prog)
    if isinstance(err, WriteError):
        fail(str(err), prog)
        return 1
    if isinstance(err, SchedulerLost):
        where = f" to {err.csv}" if err.csv is not None else ""
        fail(f"{err}; wrote the {err.total - err.not_run} finished rows and "
             f"{err.not_run} 'not run' rows{where}", prog)
        return 1
    return None


#: what argparse takes for a negative number (the value of an option, not an option): its own
#: pattern (-4, -0.5) with exponents and -inf/-nan too
NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|infinity|nan)$",
                             re.IGNORECASE)


def _one_line_errors(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Make argparse's errors of ``parser``, unrecognized arguments included, one line, and
    let its options take any negative number (``--c1 -1e-300``, ``--c1 -inf``)."""
    parser._negative_number_matcher = NEGATIVE_NUMBER

    def error(message: str):
        sys.exit(fail(message, parser.prog))

    parse_known = parser.parse_known_args

    def parse_known_args(args=None, namespace=None):
        ns, extras = parse_known(args, namespace)
        if extras:
            error(f"unrecognized arguments: {' '.join(extras)}")
        return ns, extras

    parser.error = error
    parser.parse_known_args = parse_known_args
    return parser


def subcommand(subparsers: argparse._SubParsersAction, name: str,
               **kwargs) -> argparse.ArgumentParser:
    """``subparsers.add_parser(name, **kwargs)`` with one-line errors."""
    return _one_line_errors(subparsers.add_parser(name, **kwargs))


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
    """``KEY=V1,V2,...`` -> (key, [values]); ArgError if malformed."""
    key, sep, values = text.partition("=")
    key = key.strip()
    if not sep or not key or not values.strip():
        raise ArgError(f"--set {text!r}: expected KEY=V1,V2,...")
    parsed = [parse_value(v) for v in split_values(values)]
    if any(v == "" for v in parsed):
        raise ArgError(f"--set {text!r}: empty value")
    return key, parsed


def _parse_override(text: str) -> tuple[str, Any]:
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise ArgError(f"--set {text!r}: expected KEY=VALUE")
    return key.strip(), parse_value(value.strip())


def once_each(pairs: Iterable[tuple[str, Any]]) -> dict[str, Any]:
    """{key: value} of ``--set`` pairs; ArgError naming a key given twice."""
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise ArgError(f"--set {key}: given twice")
        out[key] = value
    return out


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """``--set KEY=VALUE`` items as {dotted key: value}; ArgError naming a malformed item or
    a key given twice."""
    return once_each(_parse_override(item) for item in items)


def add_set_option(parser: argparse.ArgumentParser) -> None:
    """The repeatable ``--set KEY=VALUE`` option (into ``args.set``)."""
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a field by dotted key, e.g. experiment.stop=5 "
                             "(repeatable, each key once)")


def bicycle_parameters(spec: str):
    """The bicycle parameter set ``spec`` (:func:`fmu_plant.model.params.get_parameters`: a
    built-in name or a file); ArgError naming the problem."""
    from fmu_plant.model.params import ParameterError, get_parameters

    try:
        return get_parameters(spec)
    except (ParameterError, OSError) as err:
        raise ArgError(str(err)) from None


def interrupted(prog: str, exc: KeyboardInterrupt, signum: int = signal.SIGINT) -> int:
    """Report a Ctrl-C or the signal ``signum`` (with the rows written, for a
    SweepInterrupted) and return 128 + ``signum`` (130 for SIGINT)."""
    from cosim.studies.distributed import SweepInterrupted

    if isinstance(exc, SweepInterrupted):
        where = f" to {exc.csv}" if exc.csv is not None else ""
        print(f"{prog}: interrupted ({signal.Signals(signum).name}): wrote the "
              f"{len(exc.rows)} finished of {exc.total} rows{where}", file=sys.stderr)
    else:
        print(f"{prog}: interrupted ({signal.Signals(signum).name}) before any run finished",
              file=sys.stderr)
    return 128 + signum


def output_dir_problem(option: str, out_dir: Path) -> str | None:
    """Why files could not be written into the directory ``out_dir`` of ``option`` (created if
    missing), or None."""
    for parent in (out_dir, *out_dir.parents):
        if parent.exists() and not parent.is_dir():
            return f"{option} {out_dir}: {parent} is a file, not a directory"
        if parent.exists():
            break
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return f"{option} {out_dir}: cannot create it ({exc.strerror or exc})"
    if not os.access(out_dir, os.W_OK | os.X_OK):
        return f"{option} {out_dir}: not writable"
    return None


def check_engine_options(args: argparse.Namespace) -> None:
    """Validate --workers (1 to MAX_WORKERS_PER_CPU x the CPUs; a note on stderr above the
    CPUs), --batch-size and --scheduler (ArgError naming the option)."""
    from cosim.studies.cluster import MAX_WORKERS_PER_CPU, SCHEDULER_ENV, cpus

    for option, value in (("--workers", args.workers), ("--batch-size", args.batch_size)):
        if value is not None and value < 1:
            raise ArgError(f"{option} {value}: allowed: an integer >= 1")
    most = MAX_WORKERS_PER_CPU * cpus()
    if args.workers is not None and args.workers > most:
        raise ArgError(f"--workers {args.workers}: allowed: 1 to {most} ({MAX_WORKERS_PER_CPU} "
                       f"per CPU of this machine's {cpus()}; each worker is a process)")
    if args.workers is not None and args.workers > cpus():
        print(f"note: --workers {args.workers} is more than the {cpus()} CPUs of this machine: "
              "the workers share them (at most one worker per run is started)",
              file=sys.stderr)
    if (args.scheduler or os.environ.get(SCHEDULER_ENV)) and args.workers is not None:
        raise ArgError(f"--workers sizes the embedded local cluster; with --scheduler (or "
                       f"${SCHEDULER_ENV}) the cluster's own workers run the sweep")


def add_engine_arguments(parser: argparse.ArgumentParser) -> None:
    """--scheduler, --workers and --batch-size (checked by :func:`check_engine_options`),
    --output-dir (default: .) and --quiet (no progress bar)."""
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="Dask scheduler of an existing cluster, e.g. tcp://host:8786 "
                             "(default: $BIKEFMU_SCHEDULER; without it an embedded local "
                             "cluster of --workers processes)")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="worker processes of the embedded local cluster (default: the "
                             "number of CPUs; never more than the runs; at most 8 per CPU)")
    parser.add_argument("--batch-size", type=int, default=None, metavar="N",
                        help="runs per task (default: decreasing batches, the remaining runs "
                             "over 8 tasks per worker thread, at most 16)")
    parser.add_argument("--output-dir", default=".", metavar="DIR",
                        help="where the CSV and PNG files go (default: .)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def did_you_mean(name: str, known: Iterable[str]) -> str:
    """``"; did you mean 'X'?"`` for the closest of ``known`` to ``name`` (difflib), or ""."""
    close = difflib.get_close_matches(name, list(known), n=1)
    return f"; did you mean {close[0]!r}?" if close else ""


def shipped_path(name: str, kind: str = "scenario") -> Path:
    """The file of SCENARIO (``kind`` "scenario") or STUDY (``kind`` "study"): a path, or the
    name of a shipped one; ArgError ``NAME: KIND file does not exist; did you mean 'X'?`` for
    a bare name that is neither but close to a shipped name (else the path, which the loader
    reports)."""
    if kind == "scenario":
        from cosim.project import resolve_scenario as resolve
        from cosim.project import shipped_scenarios as shipped
    else:
        from cosim.studies.montecarlo import resolve_study as resolve
        from cosim.studies.montecarlo import shipped_studies as shipped
    path = resolve(name)
    if not path.exists() and not path.suffix:
        hint = did_you_mean(name, shipped())
        if hint:
            raise ArgError(f"{name}: {kind} file does not exist{hint}")
    return path
