"""Cost of the co-simulation master (run: python benchmarks/bench_cosim.py [SECTION ...]).

Measures in this run, on scenarios/modified_straight.toml (plant + controller, feedthrough
coupling) with the project's FMUs from ``cosim.project_fmu``:

1. cost per communication step at h = 1 ms, STOP_STEP s simulated, for each plant integrator:
   * master: ``cosim.simulate`` with the scenario's outputs and the Python loop; the stepping
     loop (``cosim.engine.coupling.run``, wrapped with a timer) divided by the number of steps,
     and the whole ``simulate`` call (instantiation, initialisation and teardown included)
     divided by the same number; also the loop with every input and output recorded ("master all") and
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

import os
import sys
import time
from pathlib import Path

from _common import print_header
from _cosim_bare import run_bare_ctypes, run_bare_fmpy
from _cosim_engines import compiled_section
from _cosim_timing import LOOPS, SCENARIO, all_outputs, run_master, scenario_for

from cosim import load_scenario

INTEGRATORS = ("rk4", "dop853")
STOP_STEP = 2.0          # simulated seconds for the per-step comparison (h = 1 ms)
RTF_TARGET = {0.001: 20.0, 0.01: 100.0}
OVERHEAD_TARGET = 0.20
REPEATS = 5
RTF_REPEATS = 5
SWEEP_RUNS = 16
SWEEP_STOP = 60.0


def per_step_section() -> None:
    h = 0.001
    print(f"1. cost per communication step, h = {h * 1e3:g} ms, {STOP_STEP:g} s simulated "
          f"({round(STOP_STEP / h)} steps), best of {REPEATS} interleaved runs")
    header = (f"{'integrator':>10}  {'master loop':>11}  {'master all':>10}  "
              f"{'master whole':>12}  {'compiled':>9}  {'bare FMPy':>9}  {'bare ctypes':>11}  "
              f"{'(m-b)/b':>8}  {'(m-c)/c':>8}  {'target':>6}")
    print_header(header)
    for integrator in INTEGRATORS:
        sc = scenario_for(h, STOP_STEP, integrator)
        sc_all = all_outputs(h, STOP_STEP, integrator)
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
    print(f"   master loop: the Python loop cosim.engine.coupling.run / steps with the scenario's "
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
    print_header(header)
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
    print_header(header)
    for workers in (1, 2):
        t0 = time.perf_counter()
        rows = run_grid(SCENARIO, grid, workers=workers, fixed=fixed, progress=False)
        wall = time.perf_counter() - t0
        ok = sum(r.get("status") == "ok" for r in rows)
        print(f"{workers:>7}  {wall:>7.3f}  {len(rows) / wall:>7.2f}  {ok:>2}/{len(rows)}")
    print("   an embedded local cluster of 1 or 2 worker processes per sweep (start-up "
          "included)")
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
