"""Before/after benchmarks of two checkouts of this project, interleaved in one run.

    python benchmarks/compare_trees.py OLD_TREE NEW_TREE [--repeats N] [--raw FILE]

Each tree runs with its own interpreter (``TREE/.venv/bin/python``, a venv with the tree
installed: ``pip install --no-deps -e TREE``) and FMU cache (``BIKEFMU_CACHE=TREE/.bikefmu-cache``).
A measurement is one child process in the tree that imports the tree's own benchmark modules
(``bench_cosim``, ``bench_fmu``, ``bench_model``) and calls their functions with short settings,
the same in both trees: the master's cost per 1 ms step (Python loop, whole ``simulate`` and a
bare ctypes loop), real-time factors at 10 ms, the plant and controller FMUs' cost per step and
the vector fields.  After one warm-up round (caches, FMU builds), the rounds alternate old and
new (O N O N ...) benchmark by benchmark, every child pinned to core 0 (``taskset``).

Printed: a Markdown table with each tree's median, the median and range of the paired ratios
new / old (repeat i of new over repeat i of old, run seconds apart under the same load) and
each series' spread (max - min) / median, the noise of the machine.  Nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
from pathlib import Path

CHILDREN = {
    "cosim": r'''
import json, sys
sys.path.insert(0, "benchmarks")
import bench_cosim as b
out = {}
sc = b.scenario_for(0.001, 2.0, "rk4")
n = sc.experiment.n_steps
b.run_master(sc)
b.run_bare_ctypes(sc)
loops, wholes, bares = [], [], []
for _ in range(3):
    loop, whole = b.run_master(sc)
    loops.append(loop)
    wholes.append(whole)
    bares.append(b.run_bare_ctypes(sc))
out["cosim: 1 ms step, Python loop (us)"] = min(loops) / n * 1e6
out["cosim: 1 ms step, whole simulate() (us)"] = min(wholes) / n * 1e6
out["cosim: 1 ms step, bare ctypes loop (us)"] = min(bares) / n * 1e6
for label, extra in (("as shipped", {}),
                     ("native controller", {"components.controller.type": "native_controller"})):
    sc = b.load_scenario(b.SCENARIO, {"experiment.step": 0.01, "experiment.stop": 30.0, **extra})
    b.run_master(sc)
    whole = min(b.run_master(sc)[1] for _ in range(3))
    out[f"cosim: RTF at 10 ms, {label}"] = 30.0 / whole
print(json.dumps(out))
''',
    "fmu": r'''
import json, sys, tempfile
from pathlib import Path
sys.path.insert(0, "benchmarks")
import bench_fmu as b
from fmpy import extract
out = {}
b.REPEATS = 3
with tempfile.TemporaryDirectory() as tmp:
    tmp = Path(tmp)
    plant, ctl = b.build_plant_fmu(tmp), b.build_controller_fmu(tmp)
    plant_dir = extract(str(plant), unzipdir=str(tmp / "plant"))
    ctl_dir = extract(str(ctl), unzipdir=str(tmp / "ctl"))
    for integrator, h in (("rk4", 0.001), ("dop853", 0.01)):
        label = f"{integrator}, {h * 1e3:g} ms step"
        out[f"fmu: plant FMU, {label} (us)"] = \
            b.median(b.plant_fmu_per_step, plant, plant_dir, integrator, h) * 1e6
        out[f"fmu: plant in-process advance, {label} (us)"] = \
            b.median(b.in_process_per_step, integrator, h, False) * 1e6
    out["fmu: controller FMU, 1 ms step (us)"] = \
        b.median(b.controller_fmu_per_step, ctl, ctl_dir, 0.001, 5000) * 1e6
print(json.dumps(out))
''',
    "model": r'''
import contextlib, io, json, re, sys
sys.path.insert(0, "benchmarks")
import bench_model as b
text = io.StringIO()
with contextlib.redirect_stdout(text):
    b.main()
out = {}
for line in text.getvalue().splitlines():
    m = re.match(r"(.+?\))\s+([0-9.e+-]+)", line)
    if m:
        out["model: " + m.group(1).strip()] = float(m.group(2))
print(json.dumps(out))
''',
}


def measure(tree: Path, benchmark: str) -> dict[str, float]:
    """{figure: value} of one child run of ``benchmark`` in ``tree`` (pinned to core 0)."""
    env = dict(os.environ, BIKEFMU_CACHE=str(tree / ".bikefmu-cache"))
    env.pop("PYTHONPATH", None)
    proc = subprocess.run(["taskset", "-c", "0", str(tree / ".venv" / "bin" / "python"), "-c",
                           CHILDREN[benchmark]], cwd=tree, env=env, capture_output=True,
                          text=True, timeout=900, check=False)
    if proc.returncode:
        raise RuntimeError(f"{tree} {benchmark}: {proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def run(old: Path, new: Path, repeats: int) -> dict[str, dict[str, list[float]]]:
    """{"old"|"new": {figure: [value per repeat]}}: a warm-up round, then the rounds."""
    for benchmark in CHILDREN:
        measure(old, benchmark), measure(new, benchmark)
    series: dict[str, dict[str, list[float]]] = {"old": {}, "new": {}}
    for r in range(repeats):
        for benchmark in CHILDREN:
            for label, tree in (("old", old), ("new", new)):
                for figure, value in measure(tree, benchmark).items():
                    series[label].setdefault(figure, []).append(value)
        print(f"round {r + 1}/{repeats} done", flush=True)
    return series


def table(series: dict[str, dict[str, list[float]]]) -> str:
    """The Markdown table of the module docstring."""
    header = ("| benchmark | old (median) | new (median) | new / old: median of pairs | "
              "pairs: min - max | spread old | spread new |")
    lines = [header, "| --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for figure, old in series["old"].items():
        new = series["new"][figure]
        pairs = sorted(n / o for o, n in zip(old, new))
        mo, mn = statistics.median(old), statistics.median(new)
        lines.append(f"| {figure} | {mo:.4g} | {mn:.4g} | {statistics.median(pairs):.2f} | "
                     f"{pairs[0]:.2f} - {pairs[-1]:.2f} | {(max(old) - min(old)) / mo:.0%} | "
                     f"{(max(new) - min(new)) / mn:.0%} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old", type=Path, help="the old tree (with .venv)")
    parser.add_argument("new", type=Path, help="the new tree (with .venv)")
    parser.add_argument("--repeats", type=int, default=5, help="rounds after the warm-up")
    parser.add_argument("--raw", type=Path, default=None, help="also write the values (JSON)")
    args = parser.parse_args(argv)
    series = run(args.old.resolve(), args.new.resolve(), args.repeats)
    if args.raw is not None:
        args.raw.write_text(json.dumps(series, indent=1))
    print(table(series))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
