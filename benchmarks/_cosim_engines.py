"""Section 4 of bench_cosim.py: the compiled loop against libcosim and the ecos command line
on the native system, against a bare C loop, and against the Python loop with the Python
FMUs; every engine pinned to core 0."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

from _common import ROOT, print_header
from _cosim_bare import bare_library, run_bare_c
from _cosim_timing import LOOPS, NATIVE, SCENARIO, run_bikefmu, run_master

sys.path.insert(0, str(ROOT / "tests"))

from engines import ecos_binary

from cosim import load_scenario, write_ssp

#: the variables every engine records at every step (section 4)
RECORDED = ["plant.theta", "plant.delta", "controller.steer_command"]
ENGINE_STOP = 60.0
ENGINE_REPEATS = 5
PYTHON_FMU_TARGET = 1.4  # compiled loop / Python loop, Python FMUs at 1 ms
BARE_TARGET = 0.20       # (compiled loop - bare C loop) / bare C loop

#: libcosim in a child process: from_ssp_file, a time-series observer on RECORDED with room for
#: every sample, simulate_until(stop); prints its wall time (s) and the number of samples read
#: back (time_series_real_samples drops the last one)
LIBCOSIM_CHILD = """
import sys, time
from libcosimpy.CosimEnums import CosimVariableType
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver
log_output_level(CosimLogLevel.WARNING)
ssp, stop, step, recorded = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
n = round(stop / step)
t0 = time.perf_counter()
execution = CosimExecution.from_ssp_file(ssp)
observer = CosimObserver.create_time_series(buffer_size=n + 2)
execution.add_observer(observer)
for var in recorded.split(","):
    comp, name = var.split(".", 1)
    index = execution.slave_index_from_instance_name(comp)
    vr = {v.name.decode(): v.reference for v in execution.slave_variables(index)}[name]
    observer.start_time_series(index, vr, CosimVariableType.REAL)
assert execution.simulate_until(round(stop * 1e9))
wall = time.perf_counter() - t0
samples = observer.time_series_real_samples(index, vr, from_step=0, sample_count=n + 2)
print(wall, len(samples[0]))
"""

ECOS_CSV_CONFIG = """<?xml version="1.0" encoding="UTF-8"?>
<ecos:CsvConfig xmlns:ecos="http://github.com/Ecos-platform/libecos/resources/schema/CsvConfig.xsd">
  <ecos:components>
{components}
  </ecos:components>
</ecos:CsvConfig>
"""


def _ecos_config(path: Path) -> Path:
    """The ecos CLI's CSV configuration recording RECORDED."""
    by_comp: dict[str, list[str]] = {}
    for var in RECORDED:
        comp, name = var.split(".", 1)
        by_comp.setdefault(comp, []).append(name)
    components = "\n".join(
        f'    <ecos:component name="{comp}">'
        + "".join(f'<ecos:variable name="{n}"/>' for n in names) + "</ecos:component>"
        for comp, names in by_comp.items())
    path.write_text(ECOS_CSV_CONFIG.format(components=components))
    return path


def run_libcosim(ssp: Path, stop: float, step: float) -> float:
    """Wall s of libcosim's run of ``ssp`` (child process; instantiation included)."""
    proc = subprocess.run([sys.executable, "-c", LIBCOSIM_CHILD, str(ssp), repr(stop),
                           repr(step), ",".join(RECORDED)], capture_output=True, text=True,
                          check=True)
    wall, samples = proc.stdout.split()
    if int(samples) != round(stop / step):
        raise RuntimeError(f"libcosim recorded {samples} samples")
    return float(wall)


def run_ecos_cli(ecos: Path, ssp: Path, stop: float, step: float, work: Path,
                 parallel: bool) -> float:
    """Wall s of the ecos command line's run of ``ssp`` (the whole process), recording
    RECORDED (--csvConfig)."""
    args = [str(ecos), "simulate", "--path", str(ssp), "--stopTime", repr(stop), "--stepSize",
            repr(step), "--parameterSet", "start", "--csvConfig",
            str(_ecos_config(work / "CsvConfig.xml"))] + ([] if parallel else ["--noParallel"])
    t0 = time.perf_counter()
    proc = subprocess.run(args, cwd=work, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    if "Wrote CSV data to file" not in proc.stdout + proc.stderr:
        raise RuntimeError(f"ecos failed ({proc.returncode}): {proc.stderr[-500:]}")
    return wall


def _bikefmu_wall(path: str, overrides: dict, loop: str) -> float:
    return run_bikefmu(path, overrides, loop)[1]


def _ratios(label: str, h: float, wall: float, refs: dict[str, float]) -> None:
    ratios = "  ".join(f"{wall / ref:>6.2f}x {name}" for name, ref in refs.items())
    print(f"{label:>38}  {h * 1e3:>4g}ms  {wall:>7.3f}  {ENGINE_STOP / wall:>7.1f}  {ratios}")


def compiled_section() -> None:
    """4. the compiled loop: against libcosim and the ecos CLI on the native system, against
    a bare C loop, against the Python loop with the Python FMUs; every engine pinned to
    core 0 (os.sched_setaffinity, inherited by the engines' processes)."""
    old = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {0})
    try:
        with tempfile.TemporaryDirectory() as tmp:
            work = Path(tmp)
            _engines(work)
            _bare(work)
        _python_fmus()
    finally:
        os.sched_setaffinity(0, old)


def _engines(work: Path) -> None:
    ecos = ecos_binary(work)
    print(f"4a. native system ({Path(NATIVE).name}: BicyclePlantNative + "
          f"SteeringControllerNative), {ENGINE_STOP:g} s, recording {', '.join(RECORDED)} at "
          f"every step, pinned to core 0,\n    best of {ENGINE_REPEATS}; wall s with "
          "instantiation (bikefmu: load_scenario + simulate; libcosim: from_ssp_file + "
          "observer + simulate_until;\n    ecos CLI: the whole process)")
    header = f"{'run':>38}  {'h':>6}  {'wall s':>7}  {'RTF':>7}  ratios"
    print_header(header, 30)
    for h in (0.001, 0.01):
        overrides = {"experiment.step": h, "experiment.stop": ENGINE_STOP,
                     "outputs.variables": RECORDED}
        ssp = work / f"native_{h!r}.ssp"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the export's Jacobi warning
            write_ssp(load_scenario(NATIVE, overrides), ssp)
        ecos_work = work / f"ecos_{h!r}"
        ecos_work.mkdir()
        runs = {
            "libcosim": (run_libcosim, ssp, ENGINE_STOP, h),
            "ecos CLI": (run_ecos_cli, ecos, ssp, ENGINE_STOP, h, ecos_work, False),
            "ecos CLI (parallel)": (run_ecos_cli, ecos, ssp, ENGINE_STOP, h, ecos_work, True),
            **{f"bikefmu {loop}{suffix}": (_bikefmu_wall, NATIVE, {**overrides, **extra}, loop)
               for loop in LOOPS
               for suffix, extra in (("", {}), (" jacobi", {"experiment.coupling": "jacobi"}))},
        }
        best = {name: float("inf") for name in runs}
        for _ in range(ENGINE_REPEATS):
            for name, (run, *args) in runs.items():
                best[name] = min(best[name], run(*args))
        refs = {"libcosim": best["libcosim"],
                "ecos CLI": min(best["ecos CLI"], best["ecos CLI (parallel)"])}
        for name, wall in best.items():
            _ratios(name, h, wall, refs)
        print()
    print("   ratios: wall s / that of libcosim, / that of the faster ecos CLI (--noParallel "
          "or not); bikefmu as shipped (feedthrough) and with coupling = jacobi (as the "
          "engines step)")
    print()


def _bare(work: Path) -> None:
    bare = bare_library(work)
    h = 0.001
    overrides = {"experiment.step": h, "experiment.stop": ENGINE_STOP,
                 "outputs.variables": RECORDED}
    sc = load_scenario(NATIVE, overrides)
    n = sc.experiment.n_steps
    run_bare_c(sc, bare)
    compiled_loops, bares = [], []
    for _ in range(ENGINE_REPEATS):
        compiled_loops.append(run_master(sc, "compiled")[0])
        bares.append(run_bare_c(sc, bare))
    c, b = min(compiled_loops) / n, min(bares) / n
    print(f"4b. native system, h = 1 ms, {ENGINE_STOP:g} s, pinned: cost per step of the "
          f"compiled loop {c * 1e6:.2f} us, of a bare C loop making the same FMI calls "
          f"(benchmarks/bare_loop.c) {b * 1e6:.2f} us: {(c - b) / b:+.1%} "
          f"(target <= +{BARE_TARGET:.0%}); loop RTF {1e-3 / c:.0f} / {1e-3 / b:.0f}")
    print()


def _python_fmus() -> None:
    h = 0.001
    overrides = {"experiment.step": h}
    runs = {loop: [] for loop in LOOPS}
    for loop in LOOPS:
        run_bikefmu(SCENARIO, overrides, loop)  # warm-up
    for _ in range(ENGINE_REPEATS):
        for loop in LOOPS:
            runs[loop].append(run_bikefmu(SCENARIO, overrides, loop))
    stop = load_scenario(SCENARIO).experiment.stop
    print(f"4c. Python FMUs ({Path(SCENARIO).name} as shipped, every input and output "
          f"recorded), h = 1 ms, {stop:g} s, pinned, best of {ENGINE_REPEATS}:")
    best = {loop: (min(r[0] for r in rs), min(r[1] for r in rs)) for loop, rs in runs.items()}
    for loop, (inner, whole) in best.items():
        print(f"{loop:>10}: whole {whole:.3f} s (RTF {stop / whole:.1f}), loop {inner:.3f} s "
              f"(RTF {stop / inner:.1f})")
    py, co = best["python"], best["compiled"]
    print(f"   compiled loop {py[1] / co[1]:.2f}x faster than the Python loop (whole), "
          f"{py[0] / co[0]:.2f}x (loop only); target >= {PYTHON_FMU_TARGET}x")
    print()
