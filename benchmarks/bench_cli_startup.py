"""Start-up time of the ``bikefmu`` command (run: python benchmarks/bench_cli_startup.py
[--repeats N]).

Wall time of a fresh interpreter running ``bikefmu --help``, ``bikefmu --version`` and
``bikefmu run --list`` (``python -m cosim.cli ...``, this checkout first on the path), each
next to ``python -c pass`` measured in the same run (the interpreter's own start, the floor),
interleaved command by command; prints the median and the minimum over the repeats and the
median minus the baseline.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

from _common import ROOT, print_header

COMMANDS = {
    "python -c pass (baseline)": ["-c", "pass"],
    "bikefmu --help": ["-m", "cosim.cli", "--help"],
    "bikefmu --version": ["-m", "cosim.cli", "--version"],
    "bikefmu run --list": ["-m", "cosim.cli", "run", "--list"],
}


def wall_seconds(args: list[str], env: dict[str, str]) -> float:
    """Wall time of one ``python ARGS`` run (its output discarded)."""
    start = time.perf_counter()
    subprocess.run([sys.executable, *args], env=env, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=21)
    repeats = parser.parse_args().repeats
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}
    times: dict[str, list[float]] = {name: [] for name in COMMANDS}
    for name, args in COMMANDS.items():  # warm-up: the file cache, byte-compiled modules
        wall_seconds(args, env)
    for _ in range(repeats):
        for name, args in COMMANDS.items():
            times[name].append(wall_seconds(args, env))
    base = statistics.median(times["python -c pass (baseline)"])
    print(f"{repeats} runs each, interleaved; {sys.executable}")
    print_header(f"{'command':<28} {'median ms':>10} {'min ms':>8} {'- baseline ms':>14}")
    for name, runs in times.items():
        median = statistics.median(runs)
        print(f"{name:<28} {median * 1e3:>10.1f} {min(runs) * 1e3:>8.1f} "
              f"{(median - base) * 1e3:>14.1f}")


if __name__ == "__main__":
    main()
