"""Cost of the native and the Python plant FMU (run: python benchmarks/bench_native_plant.py).

Builds BicyclePlant.fmu and BicyclePlantNative.fmu into a temporary directory and measures, in
this run, mode 'servo', integrator 'rk4' (1 ms substeps), closed loop steer_command =
-4 theta, wheel speed 7 rad/s, theta0 = 0.05:

(a) one communication step of h = 1 ms, setReal(steer_command, wheel_speed_command) + doStep
    + getReal(theta, theta_measured, delta_measured), and the same reading all 11 Real outputs
    (the steer torque computed every step):
    * the native FMU in a native host: a C driver compiled here with gcc that loads the FMU's
      shared library with dlopen (clock_gettime, N_C steps, best of REPEATS runs; the Python
      FMU is not run there: with libpython preloaded the interpreter's heap breaks down in
      such a host after some hundred steps, with or without this project's changes);
    * both FMUs in FMPy (``fmpy.fmi2.FMU2Slave``, ``bench_fmu.plant_fmu_per_step``; median of
      REPEATS runs);
(b) real-time factor (simulated s / wall s of ``cosim.simulate``, instantiation
    included) of scenarios/modified_straight.toml (60 s) with both Python FMUs against
    scenarios/modified_straight_native.toml with both native FMUs, at h = 1 ms and 10 ms
    (best of RTF_REPEATS runs after a warm-up, Python and native runs interleaved,
    ``_cosim_timing.run_master``), with the Python loop and with
    the compiled loop (``--loop``) of the master;
(c) instructions per step of (a)'s C driver under valgrind's callgrind (where valgrind is
    installed): a count, repeatable under any load, for comparing builds and machines.

Prints microseconds per step, real-time factors and the ratios Python / native.  Targets:
native step <= 3 us in the C driver, real-time factor ratio >= 3.  Nothing is asserted.
"""

from __future__ import annotations

import re
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

from _cosim_timing import run_master
from bench_fmu import GAIN, OMEGA, THETA0, plant_fmu_per_step
from bench_native_controller import (
    DRIVER_FRAME,
    DRIVER_FUNCTIONS,
    compile_driver,
    driver_command,
    run_driver,
)
from bench_native_controller import REPEATS as DRIVER_RUNS  # runs per driver process
from fmpy import extract, read_model_description

from cosim import load_scenario
from fmu_plant.fmu.build import build_plant_fmu
from fmu_plant.fmu.build_native import build_native_plant_fmu

H = 1e-3
N_C = 100_000
N_I = 2_000  # steps per callgrind run (c)
REPEATS = 5
RTF_REPEATS = 5
SCENARIOS = HERE.parent / "scenarios"
STEP_TARGET = 3e-6
RTF_RATIO_TARGET = 3.0

DRIVER = DRIVER_FUNCTIONS + r"""
/* ARGS: VR_STEER VR_WHEEL VR_THETA0 VR_INTEGRATOR VR_OUT... (the first output is theta):
   the closed loop of the module doc */
static fmi2ValueReference in[2], out[16];
static size_t n_out;
static double y[16];

static int start(fmi2Component c, int argc, char **argv)
{
    fmi2ValueReference theta0 = atoi(argv[7]), integrator = atoi(argv[8]);
    fmi2String rk4 = "rk4";
    fmi2Real values[3] = {THETA0, 0.0, OMEGA};
    in[0] = atoi(argv[5]); in[1] = atoi(argv[6]);
    for (n_out = 0; n_out < 16 && (int)n_out + 9 < argc; n_out++) out[n_out] = atoi(argv[9 + n_out]);
    y[0] = THETA0;
    return fmi.SetString(c, &integrator, 1, &rk4) > fmi2Warning ||
           fmi.SetReal(c, &theta0, 1, values) > fmi2Warning ||
           fmi.SetReal(c, in, 2, values + 1) > fmi2Warning;
}

static int step(fmi2Component c, long k)
{
    fmi2Real u[2] = {GAIN * y[0], OMEGA};
    return fmi.SetReal(c, in, 2, u) > fmi2Warning ||
           fmi.DoStep(c, k * H, H, fmi2True) > fmi2Warning ||
           fmi.GetReal(c, out, n_out, y) > fmi2Warning;
}
""" + DRIVER_FRAME

THREE = ("theta", "theta_measured", "delta_measured")


def driver_arguments(path: Path, outputs) -> list[str]:
    """The driver's value references: inputs, theta0, integrator, then ``outputs``."""
    vr = {v.name: v.valueReference for v in read_model_description(str(path)).modelVariables}
    names = ("steer_command", "wheel_speed_command", "theta0", "integrator", *outputs)
    return [str(vr[n]) for n in names]


def driver_per_step(driver: Path, path: Path, unzipdir: str, outputs) -> float:
    """(a), C driver: best seconds per step."""
    return run_driver(driver, path, unzipdir, N_C, driver_arguments(path, outputs), False)


def instructions_per_step(driver: Path, path: Path, unzipdir: str, outputs) -> float | None:
    """(c): instructions per step of the C driver under valgrind's callgrind, a count that is
    the same for the same binary and inputs whatever else the machine does: the difference
    of runs of N_I and 2 N_I steps (start-up cancels) over the N_I DRIVER_RUNS steps it
    adds; None without valgrind."""
    if shutil.which("valgrind") is None:
        return None
    counts = []
    for n in (N_I, 2 * N_I):
        command = driver_command(driver, path, unzipdir, n, driver_arguments(path, outputs))
        proc = subprocess.run(["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null",
                               *command], capture_output=True, text=True, timeout=900,
                              check=True)
        counts.append(int(re.search(r"Collected : (\d+)", proc.stderr).group(1)))
    return (counts[1] - counts[0]) / (N_I * DRIVER_RUNS)


def rtfs(paths: dict[str, Path], h: float, loop: str) -> dict[str, float]:
    """(b): {label: best real-time factor} of the scenarios at step h with the master's
    ``loop``, their runs interleaved (a burst of load then hits both)."""
    scenarios = {k: load_scenario(p, {"experiment.step": h}) for k, p in paths.items()}
    best = dict.fromkeys(paths, 0.0)
    for repeat in range(RTF_REPEATS + 1):  # the first round warms up
        for k, scenario in scenarios.items():
            stop = scenario.experiment.stop - scenario.experiment.start
            wall = run_master(scenario, loop)[1]
            if repeat:
                best[k] = max(best[k], stop / wall)
    return best


def main() -> int:
    with tempfile.TemporaryDirectory(prefix="bikefmu_bench_native_plant_") as tmp:
        work = Path(tmp)
        fmus = {"python": build_plant_fmu(work / "python"),
                "native": build_native_plant_fmu(work / "native")}
        dirs = {k: extract(str(p), unzipdir=str(work / f"{k}-unzipped")) for k, p in fmus.items()}
        source = (f"#define THETA0 {THETA0!r}\n#define OMEGA {OMEGA!r}\n#define GAIN {GAIN!r}\n"
                  + DRIVER)
        driver = compile_driver(work, source, H)
        all_outputs = [v.name for v in read_model_description(str(fmus["native"])).modelVariables
                       if v.causality == "output" and v.type == "Real"]
        all_outputs.remove("theta")
        rows = []
        for label, outputs, every in (("3 outputs", THREE, False),
                                      ("11 outputs", ["theta", *all_outputs], True)):
            host = driver_per_step(driver, fmus["native"], dirs["native"], outputs)
            in_fmpy = {k: statistics.median(
                plant_fmu_per_step(fmus[k], dirs[k], "rk4", H, every) for _ in range(REPEATS))
                for k in fmus}
            count = instructions_per_step(driver, fmus["native"], dirs["native"], outputs)
            rows.append((label, host, in_fmpy, count))
        paths = {"python": SCENARIOS / "modified_straight.toml",
                 "native": SCENARIOS / "modified_straight_native.toml"}
        factors = {(loop, h): rtfs(paths, h, loop)
                   for loop in ("python", "compiled") for h in (0.001, 0.01)}
    print(f"plant FMU, mode 'servo', integrator 'rk4', h = {H * 1e3:g} ms, closed loop "
          f"steer_command = {GAIN:g} theta: setReal(2) + doStep + getReal per step")
    print(f"{'read':<12}{'native, C driver':>18}{'native, FMPy':>14}{'Python, FMPy':>14}"
          f"{'Python FMPy / native C':>24}{'Python / native, FMPy':>23}")
    for label, host, t, _ in rows:
        print(f"{label:<12}{host * 1e6:>16.3f}us{t['native'] * 1e6:>12.3f}us"
              f"{t['python'] * 1e6:>12.3f}us{t['python'] / host:>23.1f}x"
              f"{t['python'] / t['native']:>22.1f}x")
    print(f"   target: native step in the C driver <= {STEP_TARGET * 1e6:g} us")

    print()
    print(f"(b) cosim.simulate, modified_straight (60 s), real-time factor, best of "
          f"{RTF_REPEATS} (instantiation included)")
    print(f"{'loop':<10}{'h':>6}{'Python FMUs':>14}{'native FMUs':>14}{'native/Python':>15}")
    for (loop, h), r in factors.items():
        print(f"{loop:<10}{h * 1e3:>4g}ms{r['python']:>14.1f}{r['native']:>14.1f}"
              f"{r['native'] / r['python']:>14.1f}x")
    print(f"   target: ratio >= {RTF_RATIO_TARGET:g}")
    print()
    print("(c) instructions per step of the native FMU in the C driver (valgrind callgrind; "
          "independent of the load)")
    for label, _, _, count in rows:
        print(f"{label:<12}" + ("valgrind not found" if count is None else f"{count:>16,.0f}"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
