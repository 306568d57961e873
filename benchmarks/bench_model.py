"""Cost of the bicycle vector fields, in-process (run: python benchmarks/bench_model.py).

Prints median microseconds per evaluation of the 3-D (modified law) and 5-D (full) vector
fields, batch throughput of the lean row, and 200 s of the 3-D system at rtol 1e-8, each next
to the same loop on the 4-state linear benchmark model measured in this run (the floor).
"""

import statistics
import time

import numpy as np
from scipy.integrate import solve_ivp

from fmu_plant.analysis.systems import FullSystem, ModifiedLawSystem
from fmu_plant.model.linear import linearise
from fmu_plant.model.params import paper
from fmu_plant.model.whipple import Bicycle


def median_us(f, x, n=2000, repeats=7):
    """Median over `repeats` runs of the mean cost (us) of n calls f(0, x)."""
    runs = []
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(n):
            f(0.0, x)
        runs.append((time.perf_counter() - t) / n * 1e6)
    return statistics.median(runs)


def main():
    bike = Bicycle(paper())
    compiled = bike.ext is not None
    A = linearise(bike).state_matrix(7.0 * bike.params.R_r)
    linear_rhs = lambda t, x: A @ x
    x4 = np.array([0.1, 0.05, 0.0, 0.0])
    floor = median_us(linear_rhs, x4)
    three = ModifiedLawSystem(bike, c1=-4.0, omega0=7.0, eps=0.01, delta1=0.05)
    five = FullSystem(bike)
    rows = [
        ("3-D vector field (us/eval)", median_us(three.rhs, np.array([0.1, 0.05, -0.02])), 15.0),
        ("5-D vector field (us/eval)", median_us(five.rhs, np.array([0.1, 0.05, 0.1, 0.1, 7.0])), 25.0),
    ]
    print(f"compiled kernels: {compiled}")
    print(f"{'quantity':36s} {'value':>10s} {'target':>8s} {'/ linear floor':>15s}")
    print(f"{'linear 4-state model (us/eval)':36s} {floor:10.2f} {'':>8s} {1.0:15.1f}")
    for name, value, target in rows:
        print(f"{name:36s} {value:10.2f} {target:8.1f} {value / floor:15.1f}")

    rng = np.random.default_rng(0)
    n = 200_000
    theta, delta = rng.uniform(-0.8, 0.8, n), rng.uniform(-1.0, 1.0, n)
    t = time.perf_counter()
    bike.lean_row(theta, delta)
    batch = n / (time.perf_counter() - t)
    X = rng.uniform(-0.1, 0.1, (4, n))
    t = time.perf_counter()
    A @ X
    batch_floor = n / (time.perf_counter() - t)
    print(f"{'batch lean row (states/s)':36s} {batch:10.3g} {'2e5':>8s} {batch_floor / batch:15.1f} (floor/value)")

    t = time.perf_counter()
    solve_ivp(three.rhs, (0.0, 200.0), [0.1, 0.0, -0.1], method="DOP853", rtol=1e-8, atol=1e-10)
    sim = time.perf_counter() - t
    t = time.perf_counter()
    solve_ivp(linear_rhs, (0.0, 200.0), [0.1, 0.0, 0.0, 0.0], method="DOP853", rtol=1e-8, atol=1e-10)
    sim_floor = time.perf_counter() - t
    print(f"{'200 s of the 3-D system (s)':36s} {sim:10.3f} {2.0:8.1f} {sim / sim_floor:15.1f}")


if __name__ == "__main__":
    main()
