"""Throughput of the sweep engine and of the critical-speed Monte Carlo
(run: python benchmarks/bench_distributed.py [engine|critical-speed]).

1. engine: RUNS runs of scenarios/modified_straight.toml (60 s at h = 10 ms, the Python plant
   and controller FMUs, c1 varied), and the same of scenarios/modified_straight_native.toml
   (both native FMUs), through ``cosim.studies.distributed.run_jobs`` on an embedded
   LocalCluster of 1 and of 2 worker processes.  Both clusters are started (their start-up
   time printed) and warmed by a first sweep of one run per worker (imports, FMU archives
   fetched and unpacked); then the sweep runs REPEATS times on each, alternating (the machine
   may be shared: other load only adds time), best of each: runs/s, the ratio 2 workers /
   1 worker (target >= 1.7), the engine's overhead (1 - time in tasks / (wall x workers))
   and per run, and the scheduler's own cost per task (NOOP no-op tasks submitted together).
2. critical-speed: SAMPLES parameter sets drawn from the shipped study's relative errors and
   their exact omega_c at c1 = -4 (``cosim.studies.sampling.draw`` +
   ``fmu_plant.analysis.uncertainty.critical_speed_coefficients_batch``), one core, against a plain
   per-sample loop of ``fmu_plant.analysis.stability.critical_speed(Bicycle(params), c1)`` on
   LOOP_SAMPLES of the same sets; samples/s of both (target >= 20,000/s) and their ratio.

Nothing is asserted.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

SCENARIOS = {"Python FMUs": "modified_straight.toml", "native FMUs": "modified_straight_native.toml"}
RUNS = 24
REPEATS = 3
NOOP = 200
SAMPLES = 20000
LOOP_SAMPLES = 1000
SPEEDUP_TARGET = 1.7
SAMPLES_TARGET = 20000.0


def _noop(x):
    return x


def _jobs(n: int):
    from cosim.studies.jobs import Job
    key = "components.controller.start.c1"
    return [Job(i, {key: -3.0 - 0.05 * i, "experiment.stop": 60.0, "experiment.step": 0.01},
                0.0, {key: -3.0 - 0.05 * i}) for i in range(n)]


def _scheduler_cost(client) -> float:
    """Seconds per no-op task, submitted and gathered together."""
    t0 = time.perf_counter()
    futures = [client.submit(_noop, i, pure=False) for i in range(NOOP)]
    client.gather(futures)
    return (time.perf_counter() - t0) / NOOP


def engine_section() -> None:
    folder = Path(__file__).resolve().parents[1] / "scenarios"
    for label, name in SCENARIOS.items():
        _engine(folder / name, label)


def _engine(scenario: Path, label: str) -> None:
    """Section 1 for one scenario (``label`` names its FMUs)."""
    from cosim.studies.cluster import local_client
    from cosim.studies.distributed import run_jobs

    print(f"1. engine, {label}: {RUNS} runs of {scenario.name}, 60 s at h = 10 ms, embedded "
          f"LocalClusters of 1 and 2 workers, warm, sweeps alternated, best of {REPEATS}")
    header = (f"{'workers':>7}  {'start s':>7}  {'wall s':>7}  {'runs/s':>7}  {'batch':>5}  "
              f"{'overhead':>8}  {'per run ms':>10}  {'per task ms':>11}  {'ok':>5}")
    with contextlib.ExitStack() as stack:
        clients, start = {}, {}
        for workers in (1, 2):
            t0 = time.perf_counter()
            clients[workers] = stack.enter_context(local_client(workers))
            start[workers] = time.perf_counter() - t0
            run_jobs(scenario, _jobs(workers), client=clients[workers], batch_size=1,
                     progress=False)
        best = {}
        for _ in range(REPEATS):
            for workers, client in clients.items():
                run = run_jobs(scenario, _jobs(RUNS), client=client, progress=False)
                if workers not in best or run.stats.wall_time < best[workers].stats.wall_time:
                    best[workers] = run
        per_task = {w: _scheduler_cost(c) for w, c in clients.items()}
    print(header)
    print("-" * len(header))
    rate = {}
    for workers, run in best.items():
        s = run.stats
        rate[workers] = s.runs / s.wall_time
        ok = sum(r["status"] == "ok" for r in run.rows)
        print(f"{workers:>7}  {start[workers]:>7.2f}  {s.wall_time:>7.2f}  "
              f"{rate[workers]:>7.2f}  {s.batch_size:>5}  {100 * s.overhead_fraction:>7.1f}%  "
              f"{1e3 * s.overhead_per_run:>10.1f}  {1e3 * per_task[workers]:>11.2f}  "
              f"{ok:>2}/{s.runs}")
    print(f"   speed-up 2 / 1 workers: {rate[2] / rate[1]:.2f} (target >= {SPEEDUP_TARGET})")
    print("   overhead: 1 - time in tasks / (wall x workers); per run: the same in ms; per "
          "task: no-op tasks through the scheduler; batch: the largest")
    print()


def critical_speed_section() -> None:
    import numpy as np

    from cosim.studies.sampling import RelativeUniform, draw
    from fmu_plant.analysis.sensitivity import DEFAULT_GAMMAS
    from fmu_plant.analysis.stability import critical_speed
    from fmu_plant.analysis.uncertainty import (
        critical_speed_coefficients_batch,
        critical_speeds,
        parameter_arrays,
    )
    from fmu_plant.model.params import FIELD_INFO, BicycleParameters, paper
    from fmu_plant.model.whipple import Bicycle

    params = paper()
    variables = {k: RelativeUniform(g) for k, g in DEFAULT_GAMMAS.items()}
    nominal = params.to_dict()
    names = {info.key: info.name for info in FIELD_INFO}
    print(f"2. critical-speed Monte Carlo: {SAMPLES} samples, c1 = -4, one core")
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        d = draw(1, range(SAMPLES), variables, nominal)
        full = parameter_arrays(params, d.values)
        a, b = critical_speed_coefficients_batch(full)
        w = critical_speeds(a, b, -4.0)
        best = min(best, time.perf_counter() - t0)
    t0 = time.perf_counter()
    loop = []
    for j in range(LOOP_SAMPLES):  # the formula needs no valid bicycle: skip validation
        p = object.__new__(BicycleParameters)
        for k in full:
            object.__setattr__(p, names[k], float(full[k][j]))
        loop.append(critical_speed(Bicycle(p), -4.0).omega_c)
    loop_rate = LOOP_SAMPLES / (time.perf_counter() - t0)
    err = np.max(np.abs(np.array(loop) / w[:LOOP_SAMPLES] - 1.0))
    print(f"   vectorised: {SAMPLES / best:>9.0f} samples/s (draws included; target >= "
          f"{SAMPLES_TARGET:.0f})")
    print(f"   per-sample loop: {loop_rate:>6.0f} samples/s; ratio {SAMPLES / best / loop_rate:.1f}; "
          f"largest relative difference {err:.1e}")
    print()


SECTIONS = {"engine": engine_section, "critical-speed": critical_speed_section}


if __name__ == "__main__":
    chosen = sys.argv[1:] or list(SECTIONS)
    if not set(chosen) <= set(SECTIONS):
        sys.exit(f"sections: {', '.join(SECTIONS)}")
    print(f"bench_distributed: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}")
    for section in chosen:
        SECTIONS[section]()
