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
(b) real-time factor (simulated s / wall s of ``cosim.master.simulate``, instantiation
    included) of scenarios/modified_straight.toml (60 s) with both Python FMUs against
    scenarios/modified_straight_native.toml with both native FMUs, at h = 1 ms and 10 ms
    (best of RTF_REPEATS runs, ``bench_cosim.run_master``).

Prints microseconds per step, real-time factors and the ratios Python / native.  Targets:
native step <= 3 us in the C driver, real-time factor ratio >= 3.  Nothing is asserted.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

from bench_cosim import run_master  # noqa: E402
from bench_fmu import GAIN, OMEGA, THETA0, plant_fmu_per_step  # noqa: E402
from bench_native_controller import DRIVER_PRELUDE, compile_driver  # noqa: E402
from fmpy import extract, read_model_description  # noqa: E402

from cosim.scenario import load_scenario  # noqa: E402
from fmu_plant.build import build_plant_fmu  # noqa: E402
from fmu_plant.build_native import build_native_plant_fmu  # noqa: E402

H = 1e-3
N_C = 100_000
REPEATS = 5
RTF_REPEATS = 3
SCENARIOS = HERE.parent / "scenarios"
STEP_TARGET = 3e-6
RTF_RATIO_TARGET = 3.0

DRIVER = DRIVER_PRELUDE + r"""
/* driver LIBRARY GUID RESOURCE_URI N VR_STEER VR_WHEEL VR_THETA0 VR_INTEGRATOR VR_OUT...:
   the closed loop of the module doc, reading the outputs VR_OUT (the first is theta); prints
   the best ns per step of REPEATS runs */
int main(int argc, char **argv)
{
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "%s\n", dlerror()); return 2; }
    LOAD(fmi2Instantiate); LOAD(fmi2SetupExperiment); LOAD(fmi2EnterInitializationMode);
    LOAD(fmi2ExitInitializationMode); LOAD(fmi2SetReal); LOAD(fmi2GetReal); LOAD(fmi2SetString);
    LOAD(fmi2DoStep); LOAD(fmi2Terminate); LOAD(fmi2FreeInstance);
    long n = atol(argv[4]);
    fmi2ValueReference in[2] = {atoi(argv[5]), atoi(argv[6])};
    fmi2ValueReference theta0 = atoi(argv[7]), integrator = atoi(argv[8]);
    size_t n_out = argc - 9;
    fmi2ValueReference out[16];
    for (size_t i = 0; i < n_out && i < 16; i++) out[i] = atoi(argv[9 + i]);
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    double best = 1e300;
    for (int run = 0; run < REPEATS; run++) {
        fmi2Component c = fmi2Instantiate("bench", fmi2CoSimulation, argv[2], argv[3], &cb,
                                          fmi2False, fmi2False);
        if (!c) return 3;
        fmi2String rk4 = "rk4";
        fmi2Real start[3] = {THETA0, 0.0, OMEGA};
        if (fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) > fmi2Warning ||
            fmi2EnterInitializationMode(c) > fmi2Warning ||
            fmi2SetString(c, &integrator, 1, &rk4) > fmi2Warning ||
            fmi2SetReal(c, &theta0, 1, start) > fmi2Warning ||
            fmi2SetReal(c, in, 2, start + 1) > fmi2Warning ||
            fmi2ExitInitializationMode(c) > fmi2Warning) return 4;
        double y[16] = {THETA0};
        struct timespec t0, t1;
        clock_gettime(CLOCK_MONOTONIC, &t0);
        for (long k = 0; k < n; k++) {
            fmi2Real u[2] = {GAIN * y[0], OMEGA};
            if (fmi2SetReal(c, in, 2, u) > fmi2Warning ||
                fmi2DoStep(c, k * H, H, fmi2True) > fmi2Warning ||
                fmi2GetReal(c, out, n_out, y) > fmi2Warning) return 6;
        }
        clock_gettime(CLOCK_MONOTONIC, &t1);
        double ns = ((t1.tv_sec - t0.tv_sec) * 1e9 + (t1.tv_nsec - t0.tv_nsec)) / n;
        if (ns < best) best = ns;
        fmi2Terminate(c);
        fmi2FreeInstance(c);
    }
    printf("%.3f\n", best);
    return 0;
}
"""

THREE = ("theta", "theta_measured", "delta_measured")


def driver_per_step(driver: Path, path: Path, unzipdir: str, outputs) -> float:
    """(a), C driver: best seconds per step."""
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    library = Path(unzipdir) / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
    args = [str(driver), str(library), md.guid, (Path(unzipdir) / "resources").as_uri(),
            str(N_C),
            *(str(vr[n]) for n in ("steer_command", "wheel_speed_command", "theta0",
                                   "integrator")),
            *(str(vr[n]) for n in outputs)]
    env = {k: v for k, v in os.environ.items() if k != "LD_PRELOAD"}
    proc = subprocess.run(args, capture_output=True, text=True, env=env, timeout=900,
                          check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"driver failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return float(proc.stdout) * 1e-9


def rtf(path: Path, h: float) -> float:
    """(b): best real-time factor of the scenario at step h."""
    scenario = load_scenario(path, {"experiment.step": h})
    stop = scenario.experiment.stop - scenario.experiment.start
    run_master(scenario)  # warm-up
    return max(stop / run_master(scenario)[1] for _ in range(RTF_REPEATS))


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
            rows.append((label, host, in_fmpy))
        rtfs = {h: {"python": rtf(SCENARIOS / "modified_straight.toml", h),
                    "native": rtf(SCENARIOS / "modified_straight_native.toml", h)}
                for h in (0.001, 0.01)}
    print(f"plant FMU, mode 'servo', integrator 'rk4', h = {H * 1e3:g} ms, closed loop "
          f"steer_command = {GAIN:g} theta: setReal(2) + doStep + getReal per step")
    print(f"{'read':<12}{'native, C driver':>18}{'native, FMPy':>14}{'Python, FMPy':>14}"
          f"{'Python FMPy / native C':>24}{'Python / native, FMPy':>23}")
    for label, host, t in rows:
        print(f"{label:<12}{host * 1e6:>16.3f}us{t['native'] * 1e6:>12.3f}us"
              f"{t['python'] * 1e6:>12.3f}us{t['python'] / host:>23.1f}x"
              f"{t['python'] / t['native']:>22.1f}x")
    print(f"   target: native step in the C driver <= {STEP_TARGET * 1e6:g} us")
    print()
    print(f"(b) cosim.master.simulate, modified_straight (60 s), real-time factor, best of "
          f"{RTF_REPEATS} (instantiation included)")
    print(f"{'h':>6}{'Python FMUs':>14}{'native FMUs':>14}{'native/Python':>15}")
    for h, r in rtfs.items():
        print(f"{h * 1e3:>4g}ms{r['python']:>14.1f}{r['native']:>14.1f}"
              f"{r['native'] / r['python']:>14.1f}x")
    print(f"   target: ratio >= {RTF_RATIO_TARGET:g}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
