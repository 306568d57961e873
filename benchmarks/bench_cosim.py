"""Cost of the co-simulation master (run: python benchmarks/bench_cosim.py [SECTION ...]).

Measures in this run, on scenarios/modified_straight.toml (plant + controller, feedthrough
coupling) with the project's FMUs from ``cosim.project_fmu``:

1. cost per communication step at h = 1 ms, STOP_STEP s simulated, for each plant integrator:
   * master: ``cosim.simulate`` with the scenario's outputs and the Python loop; the stepping
     loop (``cosim.engine.master._run``, wrapped with a timer) divided by the number of steps, and the
     whole ``simulate`` call (instantiation, initialisation and teardown included) divided by
     the same number; also the loop with every input and output recorded ("master all") and
     the compiled loop ("compiled", ``cosim.engine.compiled.run``);
   * bare FMPy: a plain loop on the same two FMU instances making the master's FMI calls in
     the master's order (the batches of ``cosim.engine.exchange.plan``: one getReal/getBoolean per
     component and level, one setReal per receiving component, doStep and the ``fallen``
     check of each component) with ``fmpy.fmi2.FMU2Slave``'s methods, values passed between
     them in Python lists; nothing recorded;
   * bare ctypes: the same calls through the same preallocated ``cosim.engine.instance.Batch``
     objects the master uses (FMPy's ctypes functions), nothing else: the floor;
   * overhead (master loop - bare) / bare against both.
   Each figure is the minimum over REPEATS runs (the machine may be shared: other load only
   adds time), master and bare runs interleaved.
2. real-time factor (simulated s / wall s of ``simulate``, loading the scenario excluded) of
   the scenario as shipped (60 s, RK4 plant, every input and output recorded) at h = 1 ms and
   h = 10 ms; the same with the native (C) controller (component type ``native_controller``)
   and with the plant's DOP853 integrator (10 s); each with both loops.  Best of RTF_REPEATS
   runs.
3. sweep throughput (runs / s) of ``cosim.run_grid`` on SWEEP_RUNS runs of the scenario
   (controller gain c1 varied, stop = SWEEP_STOP s, h = 10 ms) on an embedded Dask
   LocalCluster of 1 and of 2 worker processes (their start-up included;
   benchmarks/bench_distributed.py measures warm clusters).

4. the compiled loop (``loop="compiled"``), every run pinned to core 0 (the engines' processes
   inherit the benchmark's affinity), best of ENGINE_REPEATS:
   a. the native system (scenarios/modified_straight_native.toml), ENGINE_STOP s at h = 1 ms
      and 10 ms, recording RECORDED at every step in each engine: bikefmu (load_scenario +
      simulate, both loops, as shipped and with coupling jacobi) against libcosim
      (from_ssp_file + a time-series observer on RECORDED + simulate_until, in a child
      process) and the ecos command line (the whole process, same SSP, no preload,
      --csvConfig with RECORDED; with and without --noParallel), on the SSP export;
   b. the same system at 1 ms: the compiled loop's cost per step (cosim.engine.compiled.run
      wrapped with a timer) against benchmarks/bare_loop.c, a bare C loop making the same FMI
      calls on instances set up as the master sets them up and recording the same values;
   c. the Python FMUs (modified_straight as shipped) at 1 ms: compiled against Python loop.

SECTION: per-step, rtf, sweep, compiled (default: all four, in this order).
Targets printed next to the figures: overhead <= 20 %, real-time factor >= 20 (1 ms) and
>= 100 (10 ms); the compiled loop at most 1.0x libcosim and the ecos CLI, within 20 % of the
bare C loop, at least 1.4x faster than the Python loop with the Python FMUs.  Nothing is
asserted.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from engines import ecos_binary  # noqa: E402

from cosim import load_scenario, write_ssp  # noqa: E402
from cosim.engine import compiled, master  # noqa: E402
from cosim.engine.exchange import Read, plan  # noqa: E402
from cosim.engine.instance import Instance, element  # noqa: E402

SCENARIO = str(ROOT / "scenarios" / "modified_straight.toml")
NATIVE = str(ROOT / "scenarios" / "modified_straight_native.toml")
INTEGRATORS = ("rk4", "dop853")
STOP_STEP = 2.0          # simulated seconds for the per-step comparison (h = 1 ms)
RTF_TARGET = {0.001: 20.0, 0.01: 100.0}
OVERHEAD_TARGET = 0.20
REPEATS = 5
RTF_REPEATS = 5
SWEEP_RUNS = 16
SWEEP_STOP = 60.0


# -- master -----------------------------------------------------------------------------------

class _LoopTimer:
    """Wraps a stepping loop function (``module.name``) and keeps the wall time of its last
    call."""

    def __init__(self, module, name: str):
        self.inner = getattr(module, name)
        self.last = float("nan")
        setattr(module, name, self)

    def __call__(self, *args, **kwargs):
        t0 = time.perf_counter()
        try:
            return self.inner(*args, **kwargs)
        finally:
            self.last = time.perf_counter() - t0


LOOPS = {"python": _LoopTimer(master, "_run"), "compiled": _LoopTimer(compiled, "run")}


def run_master(scenario, loop: str = "python") -> tuple[float, float]:
    """(loop wall s, whole simulate wall s) of one run with ``loop``."""
    t0 = time.perf_counter()
    result = master.simulate(scenario, loop=loop)
    whole = time.perf_counter() - t0
    if result.status != "ok":
        print(f"  warning: master run {result.status}: {result.reason}")
    return LOOPS[loop].last, whole


# -- bare loops -------------------------------------------------------------------------------

@contextlib.contextmanager
def _planned(scenario):
    """(instances, plan) of ``scenario``, initialised as the master does; freed afterwards."""
    exp = scenario.experiment
    inst = {name: Instance(comp) for name, comp in scenario.components.items()}
    try:
        for i in inst.values():
            i.initialize(exp.start, exp.stop)
        yield inst, plan(scenario, inst)
    finally:
        for i in inst.values():
            i.close()
        master._forget_imports([i.unzipdir for i in inst.values()])


def run_bare_fmpy(scenario) -> float:
    """Wall s of the master's FMI call sequence made with FMU2Slave methods (docstring)."""
    exp = scenario.experiment
    h, n, t0 = exp.step, exp.n_steps, exp.start
    with _planned(scenario) as (inst, p):
        tables = {id(t): [0.0] * len(t) for t in p.tables}
        calls = []
        for item in p.sequence:
            i = inst[item.component]
            vrs = [i.vars[v].value_reference for v in item.batch.names]
            if isinstance(item, Read):
                boolean = i.vars[item.batch.names[0]].type == "Boolean"
                get = i.fmu.getBoolean if boolean else i.fmu.getReal
                calls.append((False, get, vrs, tables[id(item.table)], item.start, None))
            else:
                calls.append((True, i.fmu.setReal, vrs, tables[id(item.source)], 0, item.pairs))
        steppers = [(i.fmu.doStep, i.fmu.getBoolean if i.checks_fallen else None,
                     [i.vars["fallen"].value_reference] if i.checks_fallen else None)
                    for i in inst.values()]
        start_time = time.perf_counter()
        for k in range(n + 1):
            for is_set, call, vrs, table, start, pairs in calls:
                if is_set:
                    values = [0.0] * len(vrs)
                    for i, s in pairs:
                        values[i] = table[s]
                    call(vrs, values)
                else:
                    table[start:start + len(vrs)] = call(vrs)
            if k < n:
                t = t0 + k * h
                for do_step, fallen, fallen_vr in steppers:
                    do_step(currentCommunicationPoint=t, communicationStepSize=h)
                    if fallen is not None:
                        fallen(fallen_vr)
        return time.perf_counter() - start_time


def run_bare_ctypes(scenario) -> float:
    """Wall s of the same calls through the master's own Batch objects, nothing else."""
    exp = scenario.experiment
    h, n, t0 = exp.step, exp.n_steps, exp.start
    with _planned(scenario) as (inst, p):
        calls = []
        for item in p.sequence:
            if isinstance(item, Read):
                calls.append((item.batch.read, None, None, None))
            else:
                calls.append((item.batch.write, item.batch.values, item.source, item.pairs))
        steppers = [(i.do_step, i.fallen) for i in inst.values()]
        start_time = time.perf_counter()
        for k in range(n + 1):
            for call, dst, src, pairs in calls:
                if pairs is not None:
                    for i, s in pairs:
                        dst[i] = src[s]
                call()
            if k < n:
                t = t0 + k * h
                for do_step, fallen in steppers:
                    do_step(t, h)
                    fallen()
        return time.perf_counter() - start_time


# -- sections ---------------------------------------------------------------------------------

def scenario_for(h: float, stop: float, integrator: str = "rk4", **extra):
    return load_scenario(SCENARIO, {"experiment.step": h, "experiment.stop": stop,
                                    "components.plant.start.integrator": integrator, **extra})


def _all_outputs(h: float, stop: float, integrator: str = "rk4"):
    sc = scenario_for(h, stop, integrator)
    names = [f"{c}.{v}" for c, comp in sc.components.items()
             for v, var in comp.variables.items() if var.causality in ("input", "output")]
    return scenario_for(h, stop, integrator, **{"outputs.variables": names})


def per_step_section() -> None:
    h = 0.001
    print(f"1. cost per communication step, h = {h * 1e3:g} ms, {STOP_STEP:g} s simulated "
          f"({round(STOP_STEP / h)} steps), best of {REPEATS} interleaved runs")
    header = (f"{'integrator':>10}  {'master loop':>11}  {'master all':>10}  "
              f"{'master whole':>12}  {'compiled':>9}  {'bare FMPy':>9}  {'bare ctypes':>11}  "
              f"{'(m-b)/b':>8}  {'(m-c)/c':>8}  {'target':>6}")
    print(header)
    print("-" * len(header))
    for integrator in INTEGRATORS:
        sc = scenario_for(h, STOP_STEP, integrator)
        sc_all = _all_outputs(h, STOP_STEP, integrator)
        n = sc.experiment.n_steps
        run_master(sc)  # warm-up (imports, caches)
        run_bare_fmpy(sc)
        loops, loops_all, wholes, compiled_loops, bares, raws = [], [], [], [], [], []
        for _ in range(REPEATS):
            loop, whole = run_master(sc)
            loops.append(loop)
            wholes.append(whole)
            loops_all.append(run_master(sc_all)[0])
            compiled_loops.append(run_master(sc, "compiled")[0])
            bares.append(run_bare_fmpy(sc))
            raws.append(run_bare_ctypes(sc))
        m, ma, mw = min(loops) / n, min(loops_all) / n, min(wholes) / n
        mc, b, c = min(compiled_loops) / n, min(bares) / n, min(raws) / n
        print(f"{integrator:>10}  {m * 1e6:>9.1f}us  {ma * 1e6:>8.1f}us  {mw * 1e6:>10.1f}us  "
              f"{mc * 1e6:>7.1f}us  {b * 1e6:>7.1f}us  {c * 1e6:>9.1f}us  {(m - b) / b:>8.1%}  "
              f"{(m - c) / c:>8.1%}  {'<=' + format(OVERHEAD_TARGET, '.0%'):>6}")
    print(f"   master loop: the Python loop cosim.engine.master._run / steps with the scenario's "
          f"outputs ({len(sc.outputs.variables)} variables);\n   compiled: the compiled loop "
          f"(cosim.engine.compiled.run) / steps; master all: every input and output "
          f"({len(sc_all.outputs.variables)});\n   master whole: simulate() / steps; bare "
          "FMPy / bare ctypes: the master's FMI call sequence with FMU2Slave methods / with its "
          "Batch objects")
    print()


def _rtf_row(label: str, sc) -> None:
    stop = sc.experiment.stop - sc.experiment.start
    h = sc.experiment.step
    for loop in LOOPS:
        run_master(sc, loop)  # warm-up
        runs = [run_master(sc, loop) for _ in range(RTF_REPEATS)]
        inner = min(r[0] for r in runs)
        whole = min(r[1] for r in runs)
        print(f"{label:>34}  {loop:>8}  {h * 1e3:>4g}ms  {stop:>5g}  {whole:>7.3f}  "
              f"{stop / whole:>7.1f}  {stop / inner:>8.1f}  "
              f"{'>=' + format(RTF_TARGET[h], 'g'):>6}")


def rtf_section() -> None:
    print(f"2. real-time factor (simulated s / wall s), best of {RTF_REPEATS} runs")
    header = (f"{'run':>34}  {'loop':>8}  {'h':>6}  {'sim s':>5}  {'wall s':>7}  {'RTF':>7}  "
              f"{'RTF loop':>8}  {'target':>6}")
    print(header)
    print("-" * len(header))
    for h in RTF_TARGET:
        _rtf_row("as shipped (RK4 plant)", load_scenario(SCENARIO, {"experiment.step": h}))
        _rtf_row("native controller", load_scenario(
            SCENARIO, {"experiment.step": h, "components.controller.type": "native_controller"}))
        _rtf_row("DOP853 plant", scenario_for(h, 10.0, "dop853"))
    print("   RTF: whole simulate() (instantiation to teardown); RTF loop: stepping loop only")
    print()


def sweep_section() -> None:
    from cosim import run_grid

    c1_values = [-3.0 - 0.125 * i for i in range(SWEEP_RUNS)]
    grid = {"components.controller.start.c1": c1_values}
    fixed = {"experiment.stop": SWEEP_STOP, "experiment.step": 0.01}
    print(f"3. sweep throughput: run_grid, {len(c1_values)} runs (c1 in {c1_values}), "
          f"stop = {SWEEP_STOP:g} s, h = 10 ms")
    header = f"{'workers':>7}  {'wall s':>7}  {'runs/s':>7}  {'ok':>5}"
    print(header)
    print("-" * len(header))
    for workers in (1, 2):
        t0 = time.perf_counter()
        rows = run_grid(SCENARIO, grid, workers=workers, fixed=fixed, progress=False)
        wall = time.perf_counter() - t0
        ok = sum(r.get("status") == "ok" for r in rows)
        print(f"{workers:>7}  {wall:>7.3f}  {len(rows) / wall:>7.2f}  {ok:>2}/{len(rows)}")
    print("   an embedded local cluster of 1 or 2 worker processes per sweep (start-up "
          "included)")
    print()


# -- the compiled loop against the engines and a bare C loop ----------------------------------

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


def run_bikefmu(path: str, overrides: dict, loop: str) -> tuple[float, float]:
    """(loop wall s, wall s of load_scenario + simulate) of one run."""
    t0 = time.perf_counter()
    sc = load_scenario(path, overrides)
    result = master.simulate(sc, loop=loop)
    wall = time.perf_counter() - t0
    if result.status != "ok":
        raise RuntimeError(f"{path}: {result.reason}")
    return LOOPS[loop].last, wall


class _Batch(ctypes.Structure):
    _fields_ = [("get", ctypes.c_void_p), ("set", ctypes.c_void_p), ("component", ctypes.c_void_p),
                ("vrs", ctypes.c_void_p), ("n", ctypes.c_size_t), ("values", ctypes.c_void_p),
                ("n_pairs", ctypes.c_size_t), ("dst", ctypes.c_void_p),
                ("src", ctypes.c_void_p)]


class _Stepper(ctypes.Structure):
    _fields_ = [("do_step", ctypes.c_void_p), ("component", ctypes.c_void_p),
                ("get_fallen", ctypes.c_void_p), ("fallen_vr", ctypes.c_void_p),
                ("fallen", ctypes.c_void_p)]


def _bare_library(work: Path) -> ctypes.CDLL:
    """benchmarks/bare_loop.c built with gcc into ``work``."""
    lib = work / "bare_loop.so"
    subprocess.run(["gcc", "-O2", "-std=c99", "-shared", "-fPIC", "-ffp-contract=off",
                    "-Wall", "-Wextra", "-pedantic", "-o", str(lib),
                    str(ROOT / "benchmarks" / "bare_loop.c")], check=True)
    bare = ctypes.CDLL(str(lib))
    bare.bare_loop.restype = ctypes.c_long
    bare.bare_loop.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p,
                               ctypes.c_size_t, ctypes.c_void_p, ctypes.c_size_t,
                               ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_long]
    return bare


def run_bare_c(scenario, bare: ctypes.CDLL) -> float:
    """Wall s of bare_loop.c making the master's FMI calls (Real batches) on instances set up
    as the master sets them up, recording the scenario's outputs."""
    exp = scenario.experiment
    with _planned(scenario) as (inst, p):
        keep: list = []
        batches = (_Batch * len(p.sequence))()
        for b, item in zip(batches, p.sequence):
            read = isinstance(item, Read)
            call = item.batch.call(write=not read)
            if read:
                b.get = call.function
            else:
                b.set = call.function
            b.component, b.vrs, b.n, b.values = call.component, call.vrs, call.n, call.values
            if not read:
                dst = (ctypes.c_size_t * len(item.pairs))(*(i for i, _ in item.pairs))
                src = (ctypes.c_void_p * len(item.pairs))(
                    *(element(item.source, s) for _, s in item.pairs))
                keep += [dst, src]
                b.n_pairs, b.dst, b.src = len(item.pairs), ctypes.addressof(dst), \
                    ctypes.addressof(src)
        steppers = (_Stepper * len(inst))()
        for x, i in zip(steppers, inst.values()):
            fallen = i.fallen_call
            x.do_step, x.component = i.do_step_address, i.component.value
            if fallen is not None:
                x.get_fallen, x.fallen_vr, x.fallen = fallen.function, fallen.vrs, fallen.values
        slots = [(t, s) for t in p.tables for s in range(len(t))]
        recorded = (ctypes.c_void_p * len(p.columns))(
            *(element(*slots[r - 1]) for r in p.columns))
        rows = np.zeros((exp.n_steps + 1, 1 + len(p.columns)))
        t0 = time.perf_counter()
        done = bare.bare_loop(batches, len(batches), steppers, len(steppers), recorded,
                              len(p.columns), rows.ctypes.data, exp.start, exp.step,
                              exp.n_steps)
        wall = time.perf_counter() - t0
        if done != exp.n_steps + 1:
            raise RuntimeError(f"bare C loop stopped at point {done}")
        return wall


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
    print(header)
    print("-" * (len(header) + 30))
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
    bare = _bare_library(work)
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


SECTIONS = {"per-step": lambda: per_step_section(), "rtf": lambda: rtf_section(),
            "sweep": lambda: sweep_section(), "compiled": lambda: compiled_section()}


def main(argv: list[str] | None = None) -> int:
    names = (sys.argv[1:] if argv is None else argv) or list(SECTIONS)
    unknown = [n for n in names if n not in SECTIONS]
    if unknown:
        print(f"unknown section(s) {unknown}; choose from {list(SECTIONS)}", file=sys.stderr)
        return 2
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    print(f"bench_cosim: {Path(SCENARIO).name}, feedthrough coupling; {os.cpu_count()} CPUs, "
          f"load average {load[0]:.2f} at start")
    sc = load_scenario(SCENARIO)
    for comp in sc.components.values():
        print(f"  {comp.name}: {comp.fmu}")
    print()
    t0 = time.perf_counter()
    for name in names:
        SECTIONS[name]()
    print()
    print(f"total benchmark time {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
