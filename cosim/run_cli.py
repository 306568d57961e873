"""``bikefmu run SCENARIO [--set KEY=VALUE ...] [--output-dir DIR]`` and ``bikefmu run --list``.

SCENARIO is a scenario file or the name of a shipped scenario (``scenarios/NAME.toml``).
``--set`` overrides any field by its dotted key (``experiment.stop=5``,
``components.controller.start.c1=-3``); VALUE is read as a TOML value (number, boolean,
quoted string, array) and taken as a plain string if it is not one.  The CSV and PNG go to
``outputs.csv``/``outputs.plot`` (default ``NAME.csv``/``NAME.png``) inside ``--output-dir``
(default: the current directory).

Exit status: 0 on success, 1 if the run failed (files still written), 2 for a bad scenario
(one line on stderr), 130 on Ctrl-C (what has been simulated so far is written first).
"""

from __future__ import annotations

import argparse
import sys
import tomllib
from pathlib import Path


def shipped_scenarios() -> dict[str, tuple[Path, str]]:
    """{name: (path, description)} of the scenarios shipped in ``scenarios/``."""
    from cosim.scenario import SCENARIO_DIR

    out = {}
    for path in sorted(SCENARIO_DIR.glob("*.toml")):
        try:
            with path.open("rb") as fh:
                description = tomllib.load(fh).get("description", "")
        except (OSError, tomllib.TOMLDecodeError) as exc:
            description = f"(unreadable: {exc})"
        out[path.stem] = (path, " ".join(str(description).split()))
    return out


def parse_value(text: str):
    """A ``--set`` value: a TOML value if it parses as one, else the plain string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_overrides(items: list[str]) -> dict:
    """``--set KEY=VALUE`` items as {dotted key: value}; ValueError naming a malformed item."""
    overrides = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--set {item!r}: expected KEY=VALUE")
        overrides[key.strip()] = parse_value(value.strip())
    return overrides


def _fail(message: str) -> int:
    print(" ".join(f"bikefmu run: error: {message}".split()), file=sys.stderr)
    return 2


def _write(result, scenario, out_dir: Path) -> tuple[Path, Path]:
    from cosim.results import plot, write_csv
    csv = out_dir / (scenario.outputs.csv or f"{scenario.name}.csv")
    png = out_dir / (scenario.outputs.plot or f"{scenario.name}.png")
    return write_csv(result, csv), plot(result, png)


def _run(args: argparse.Namespace) -> int:
    if args.list:
        scenarios = shipped_scenarios()
        width = max((len(n) for n in scenarios), default=0)
        for name, (_, description) in scenarios.items():
            print(f"{name:<{width}}  {description}")
        return 0
    if args.scenario is None:
        return _fail("give a SCENARIO (file or shipped name) or --list")
    import logging
    logger = logging.getLogger("bikefmu.cosim")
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


def _simulate(args: argparse.Namespace) -> int:
    from cosim.master import SimulationInterrupted, simulate
    from cosim.scenario import ScenarioError, load_scenario, resolve_scenario

    try:
        overrides = parse_overrides(args.set)
    except ValueError as err:
        return _fail(str(err))
    out_dir = Path(args.output_dir)
    try:
        scenario = load_scenario(resolve_scenario(args.scenario), overrides)
        try:
            result = simulate(scenario)
        except SimulationInterrupted as stop:
            csv, png = _write(stop.result, scenario, out_dir)
            print(f"interrupted at t = {stop.result.fail_time!r} s: {len(stop.result)} rows "
                  f"written to {csv} and {png}", file=sys.stderr)
            return 130
    except ScenarioError as err:
        return _fail(str(err))
    except KeyboardInterrupt:  # before the run started (loading, building, initializing)
        print("bikefmu run: interrupted before the run started; nothing written",
              file=sys.stderr)
        return 130
    csv, png = _write(result, scenario, out_dir)
    print(f"{scenario.name}: {result.status}, {len(result)} rows, loop latency "
          f"{result.loop_latency!r} s")
    print(csv)
    print(png)
    if result.status != "ok":
        print(" ".join(f"bikefmu run: {scenario.name} failed at t = {result.fail_time!r} s: "
                       f"{result.reason}".split()), file=sys.stderr)
        return 1
    return 0


def add_run_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``bikefmu run``."""
    parser = subparsers.add_parser("run", help="run a co-simulation scenario (TOML)",
                                   description="Run a co-simulation scenario and write CSV + PNG.")
    parser.add_argument("scenario", nargs="?", metavar="SCENARIO",
                        help="scenario file, or the name of a shipped scenario")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a field by dotted key, e.g. experiment.stop=5 (repeatable)")
    parser.add_argument("--output-dir", default=".", metavar="DIR",
                        help="directory of the CSV and PNG (default: current directory)")
    parser.add_argument("--verbose", action="store_true",
                        help="print the FMUs' log messages on stderr")
    parser.add_argument("--list", action="store_true",
                        help="list the shipped scenarios with their descriptions")
    parser.set_defaults(func=_run)
