"""Cost of the co-simulation master (run: python benchmarks/bench_cosim.py [SECTION ...]).

Measures in this run, on scenarios/modified_straight.toml (plant + controller, feedthrough
coupling) with the project's FMUs from ``cosim.project_fmu``:

1. cost per communication step at h = 1 ms, STOP_STEP s simulated, for each plant integrator:
   * master: ``cosim.simulate`` with the scenario's outputs; the stepping loop
     (``cosim.engine.master._run``, wrapped with a timer) divided by the number of steps, and the
     whole ``simulate`` call (instantiation, initialisation and teardown included) divided by
     the same number; also the loop with every input and output recorded ("master all");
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
   and with the plant's DOP853 integrator (10 s).  Best of RTF_REPEATS runs.
3. sweep throughput (runs / s) of ``cosim.run_grid`` on SWEEP_RUNS runs of the scenario
   (controller gain c1 varied, stop = SWEEP_STOP s, h = 10 ms) on an embedded Dask
   LocalCluster of 1 and of 2 worker processes (their start-up included;
   benchmarks/bench_distributed.py measures warm clusters).

SECTION: per-step, rtf, sweep (default: all three, in this order).
Targets printed next to the figures: overhead <= 20 %, real-time factor >= 20 (1 ms) and
>= 100 (10 ms).  Nothing is asserted.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cosim import load_scenario  # noqa: E402
from cosim.engine import master  # noqa: E402
from cosim.engine.exchange import Read, plan  # noqa: E402
from cosim.engine.instance import Instance  # noqa: E402

SCENARIO = str(Path(__file__).resolve().parents[1] / "scenarios" / "modified_straight.toml")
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
    """Wraps cosim.engine.master._run and keeps the wall time of the last call."""

    def __init__(self):
        self.inner = master._run
        self.last = float("nan")

    def __call__(self, *args, **kwargs):
        t0 = time.perf_counter()
        try:
            return self.inner(*args, **kwargs)
        finally:
            self.last = time.perf_counter() - t0


LOOP = _LoopTimer()
master._run = LOOP


def run_master(scenario) -> tuple[float, float]:
    """(loop wall s, whole simulate wall s) of one run."""
    t0 = time.perf_counter()
    result = master.simulate(scenario)
    whole = time.perf_counter() - t0
    if result.status != "ok":
        print(f"  warning: master run {result.status}: {result.reason}")
    return LOOP.last, whole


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
              f"{'master whole':>12}  {'bare FMPy':>9}  {'bare ctypes':>11}  "
              f"{'(m-b)/b':>8}  {'(m-c)/c':>8}  {'target':>6}")
    print(header)
    print("-" * len(header))
    for integrator in INTEGRATORS:
        sc = scenario_for(h, STOP_STEP, integrator)
        sc_all = _all_outputs(h, STOP_STEP, integrator)
        n = sc.experiment.n_steps
        run_master(sc)  # warm-up (imports, caches)
        run_bare_fmpy(sc)
        loops, loops_all, wholes, bares, raws = [], [], [], [], []
        for _ in range(REPEATS):
            loop, whole = run_master(sc)
            loops.append(loop)
            wholes.append(whole)
            loops_all.append(run_master(sc_all)[0])
            bares.append(run_bare_fmpy(sc))
            raws.append(run_bare_ctypes(sc))
        m, ma, mw = min(loops) / n, min(loops_all) / n, min(wholes) / n
        b, c = min(bares) / n, min(raws) / n
        print(f"{integrator:>10}  {m * 1e6:>9.1f}us  {ma * 1e6:>8.1f}us  {mw * 1e6:>10.1f}us  "
              f"{b * 1e6:>7.1f}us  {c * 1e6:>9.1f}us  {(m - b) / b:>8.1%}  {(m - c) / c:>8.1%}  "
              f"{'<=' + format(OVERHEAD_TARGET, '.0%'):>6}")
    print(f"   master loop: cosim.engine.master._run / steps with the scenario's outputs "
          f"({len(sc.outputs.variables)} variables); master all: every input and output "
          f"({len(sc_all.outputs.variables)});\n   master whole: simulate() / steps; bare "
          "FMPy / bare ctypes: the master's FMI call sequence with FMU2Slave methods / with its "
          "Batch objects")
    print()


def _rtf_row(label: str, sc) -> None:
    stop = sc.experiment.stop - sc.experiment.start
    h = sc.experiment.step
    run_master(sc)  # warm-up
    runs = [run_master(sc) for _ in range(RTF_REPEATS)]
    loop = min(r[0] for r in runs)
    whole = min(r[1] for r in runs)
    print(f"{label:>34}  {h * 1e3:>4g}ms  {stop:>5g}  {whole:>7.3f}  {stop / whole:>7.1f}  "
          f"{stop / loop:>8.1f}  {'>=' + format(RTF_TARGET[h], 'g'):>6}")


def rtf_section() -> None:
    print(f"2. real-time factor (simulated s / wall s), best of {RTF_REPEATS} runs")
    header = (f"{'run':>34}  {'h':>6}  {'sim s':>5}  {'wall s':>7}  {'RTF':>7}  "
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


SECTIONS = {"per-step": lambda: per_step_section(), "rtf": lambda: rtf_section(),
            "sweep": lambda: sweep_section()}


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
