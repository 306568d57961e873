"""Cost per step of the native and the Python controller FMU (run: python benchmarks/bench_native_controller.py).

Builds SteeringController.fmu and SteeringControllerNative.fmu into a temporary directory and
measures, for each, the cost of one communication step = setReal(theta_measured,
delta_measured) + doStep + getReal(steer_command, wheel_speed_command), law 'modified', h = 1 ms:

(a) in FMPy (``fmpy.fmi2.FMU2Slave``, ``bench_fmu.controller_fmu_per_step``), the median over
    REPEATS runs of the mean over 20 000 steps;
(b) in a native host: a small C driver compiled here with gcc that loads the FMU's shared
    library with dlopen and calls the FMI functions in a loop (clock_gettime; N_C steps for the
    native FMU, N_C / 10 for the Python one; best of REPEATS runs).  The Python FMU needs libpython in the process there: the driver runs with
    LD_PRELOAD for it, and without for the native FMU.

Also (c), for scale, the Python law alone in this interpreter (advance_intercept +
steer_command, no FMI).  Prints microseconds per step and the ratios Python / native.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

from bench_fmu import controller_fmu_per_step
from fmpy import extract, read_model_description

from fmu_controller.build import build_controller_fmu
from fmu_controller.build_native import build_native_controller_fmu
from fmu_controller.laws import ControlLaw, advance_intercept, steer_command
from fmukit.source_fmu import fmi2_headers

H = 1e-3
N_FMPY = 20_000
N_C = 200_000
REPEATS = 5
PARAMS = {"c1": -2.0, "c0": 0.05, "eps": 0.3, "delta1": 0.05, "delta_star": 0.02}

#: the frame of the C drivers (also benchmarks/bench_native_plant.py): ``driver LIBRARY GUID
#: RESOURCE_URI N ARGS...`` runs REPEATS times: instantiate, set up, enter initialization,
#: ``start(c, argc, argv)`` (the model's parameters), exit initialization, N times
#: ``step(c, k)`` (one communication step, timed), terminate, free; prints the best ns per step.
#: A driver is the model's ``start`` and ``step`` followed by DRIVER_FRAME.
DRIVER_FRAME = r"""
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

static void logger(fmi2ComponentEnvironment e, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    va_list args;
    va_start(args, message);
    fprintf(stderr, "%s [%s]: ", name, category);
    vfprintf(stderr, message, args);
    fprintf(stderr, "\n");
    va_end(args);
}

#define LOAD(name) if (!(fmi.name = (fmi2##name##TYPE *)dlsym(lib, "fmi2" #name))) return 2

int main(int argc, char **argv)
{
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "%s\n", dlerror()); return 2; }
    LOAD(Instantiate); LOAD(SetupExperiment); LOAD(EnterInitializationMode);
    LOAD(ExitInitializationMode); LOAD(SetReal); LOAD(GetReal); LOAD(SetString); LOAD(DoStep);
    LOAD(Terminate); LOAD(FreeInstance);
    long n = atol(argv[4]);
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    double best = 1e300;
    for (int run = 0; run < REPEATS; run++) {
        fmi2Component c = fmi.Instantiate("bench", fmi2CoSimulation, argv[2], argv[3], &cb,
                                          fmi2False, fmi2False);
        if (!c) return 3;
        if (fmi.SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) > fmi2Warning ||
            fmi.EnterInitializationMode(c) > fmi2Warning || start(c, argc, argv)) return 4;
        if (fmi.ExitInitializationMode(c) > fmi2Warning) return 5;
        struct timespec t0, t1;
        clock_gettime(CLOCK_MONOTONIC, &t0);
        for (long k = 0; k < n; k++)
            if (step(c, k)) return 6;
        clock_gettime(CLOCK_MONOTONIC, &t1);
        double ns = ((t1.tv_sec - t0.tv_sec) * 1e9 + (t1.tv_nsec - t0.tv_nsec)) / n;
        if (ns < best) best = ns;
        fmi.Terminate(c);
        fmi.FreeInstance(c);
    }
    printf("%.3f\n", best);
    return 0;
}
"""

#: the FMI functions of the drivers (the model part uses them, DRIVER_FRAME loads them)
DRIVER_FUNCTIONS = r"""
#include "fmi2Functions.h"

static struct {
    fmi2InstantiateTYPE *Instantiate;
    fmi2SetupExperimentTYPE *SetupExperiment;
    fmi2EnterInitializationModeTYPE *EnterInitializationMode;
    fmi2ExitInitializationModeTYPE *ExitInitializationMode;
    fmi2SetRealTYPE *SetReal;
    fmi2GetRealTYPE *GetReal;
    fmi2SetStringTYPE *SetString;
    fmi2DoStepTYPE *DoStep;
    fmi2TerminateTYPE *Terminate;
    fmi2FreeInstanceTYPE *FreeInstance;
} fmi;
"""

DRIVER = DRIVER_FUNCTIONS + r"""
/* ARGS: VR_THETA VR_DELTA VR_STEER VR_WHEEL VR_LAW, then pairs (VR VALUE) of Real parameters;
   law 'modified', lean theta_k+1 = 0.999 theta_k - 0.001 steer_command_k */
static fmi2ValueReference in[2], out[2];
static double theta, y[2];

static int start(fmi2Component c, int argc, char **argv)
{
    fmi2ValueReference law = atoi(argv[9]);
    fmi2String modified = "modified";
    in[0] = atoi(argv[5]); in[1] = atoi(argv[6]); out[0] = atoi(argv[7]); out[1] = atoi(argv[8]);
    theta = 0.05;
    if (fmi.SetString(c, &law, 1, &modified) > fmi2Warning) return 1;
    for (int i = 10; i + 1 < argc; i += 2) {
        fmi2ValueReference vr = atoi(argv[i]);
        fmi2Real v = atof(argv[i + 1]);
        if (fmi.SetReal(c, &vr, 1, &v) > fmi2Warning) return 1;
    }
    return 0;
}

static int step(fmi2Component c, long k)
{
    fmi2Real u[2] = {theta, 0.0};
    if (fmi.SetReal(c, in, 2, u) > fmi2Warning ||
        fmi.DoStep(c, k * H, H, fmi2True) > fmi2Warning ||
        fmi.GetReal(c, out, 2, y) > fmi2Warning) return 1;
    theta = 0.999 * theta - 0.001 * y[0];
    return 0;
}
""" + DRIVER_FRAME


def libpython() -> str:
    import sysconfig
    return os.path.join(sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("INSTSONAME"))


def compile_driver(work: Path, source: str = DRIVER, h: float = H) -> Path:
    """gcc a C driver (it includes FMPy's fmi2Functions.h for the function types)."""
    (work / "driver.c").write_text(source)
    exe = work / "driver"
    subprocess.run(["gcc", "-O2", f"-DH={h!r}", f"-DREPEATS={REPEATS}", "-I",
                    str(fmi2_headers()), "-o", str(exe), "driver.c", "-ldl"],
                   cwd=work, check=True)
    return exe


def driver_command(driver: Path, path: Path, unzipdir: str, n: int,
                   args: list[str]) -> list[str]:
    """``driver LIBRARY GUID RESOURCE_URI n args...`` on the FMU at ``path`` (unpacked in
    ``unzipdir``)."""
    md = read_model_description(str(path))
    library = Path(unzipdir) / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
    return [str(driver), str(library), md.guid, (Path(unzipdir) / "resources").as_uri(),
            str(n), *args]


def run_driver(driver: Path, path: Path, unzipdir: str, n: int, args: list[str],
               preload: bool) -> float:
    """Best seconds per step of the driver (``driver_command``), with libpython preloaded if
    ``preload``."""
    command = driver_command(driver, path, unzipdir, n, args)
    env = {k: v for k, v in os.environ.items() if k != "LD_PRELOAD"}
    if preload:
        env["LD_PRELOAD"] = libpython()
    proc = subprocess.run(command, capture_output=True, text=True, env=env, timeout=900,
                          check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"driver failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return float(proc.stdout) * 1e-9


def driver_per_step(driver: Path, path: Path, unzipdir: str, preload: bool) -> float:
    """(b): best seconds per step of the C driver."""
    vr = {v.name: v.valueReference for v in read_model_description(str(path)).modelVariables}
    args = [str(vr[n]) for n in ("theta_measured", "delta_measured", "steer_command",
                                 "wheel_speed_command", "law")]
    for name, value in PARAMS.items():
        args += [str(vr[name]), repr(value)]
    return run_driver(driver, path, unzipdir, N_C // 10 if preload else N_C, args, preload)


def law_per_step() -> float:
    """(c): the Python law alone, mean seconds per step."""
    law = ControlLaw(law="modified", **PARAMS)
    c0, theta = law.c0, 0.05
    t0 = time.perf_counter()
    for _ in range(N_FMPY):
        c0 = advance_intercept(law, c0, theta, H)
        theta = 0.999 * theta - 0.001 * steer_command(law, theta, c0)
    return (time.perf_counter() - t0) / N_FMPY


def main() -> int:
    with tempfile.TemporaryDirectory(prefix="bikefmu_bench_native_") as tmp:
        work = Path(tmp)
        fmus = {"python": build_controller_fmu(work), "native": build_native_controller_fmu(work)}
        dirs = {k: extract(str(p), unzipdir=str(work / k)) for k, p in fmus.items()}
        driver = compile_driver(work)
        fmpy = {k: statistics.median(
            controller_fmu_per_step(fmus[k], dirs[k], H, N_FMPY, PARAMS, {"law": "modified"})
            for _ in range(REPEATS)) for k in fmus}
        host = {k: driver_per_step(driver, fmus[k], dirs[k], preload=k == "python")
                for k in fmus}
        law = statistics.median(law_per_step() for _ in range(REPEATS))
    print(f"controller FMU, law 'modified', h = {H * 1e3:g} ms: setReal(2) + doStep + "
          f"getReal(2) per step")
    print(f"{'host':<34}{'Python FMU':>12}{'native FMU':>12}{'Python/native':>15}")
    rows = [("(a) FMPy (median of 5 x 20000)", fmpy["python"], fmpy["native"]),
            ("(b) C driver, dlopen (best of 5)", host["python"], host["native"])]
    for label, py, nat in rows:
        print(f"{label:<34}{py * 1e6:>10.3f}us{nat * 1e6:>10.3f}us{py / nat:>14.1f}x")
    print(f"(c) Python law alone, no FMI: {law * 1e6:.3f} us per step")
    print(f"C driver: Python FMU with LD_PRELOAD={libpython()}, native FMU without")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
