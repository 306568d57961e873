"""A small latency sweep in one process: the sampled-data theory against co-simulations.

For ``modified_straight`` at a 20 ms communication step, with the steer-rate limit lifted
(the theory has none) and every run starting at the loop's equilibrium with the lean
perturbed by 0.01 rad, co-simulates 20 s at each lean-sensor delay and compares the growth of
|theta - theta_eq| over the run with the prediction (spectral radius rho < 1: stable).
Run: ``python examples/latency_sweep.py``.
"""

import numpy as np

from cosim import load_scenario, resolve_scenario, simulate
from cosim.studies import equilibrium_lean, equilibrium_start, loop_parameters, prediction_grid

STEP = 0.02  # s
DELAYS = (0.0, 0.06, 0.1, 0.2)  # s, multiples of STEP
FIXED = {"experiment.step": STEP, "experiment.stop": 20.0,
         "components.plant.start.steer_rate_limit": float("inf")}


def main() -> None:
    path = resolve_scenario("modified_straight")
    base = load_scenario(path, FIXED)
    params = loop_parameters(base)
    start = {**FIXED, **equilibrium_start(base, params, 0.01)}
    theta_eq = equilibrium_lean(params)
    rho = prediction_grid(params, [STEP], list(DELAYS))[0]
    print(f"h = {STEP} s, equilibrium lean {theta_eq:.5f} rad")
    agree = 0
    for delay, r in zip(DELAYS, rho, strict=True):
        result = simulate(load_scenario(path, {**start, "connections.0.delay": delay}))
        deviation = np.abs(result["plant.theta"] - theta_eq)
        grew = result.status != "ok" or deviation[-100:].max() > deviation[:100].max()
        observed, predicted = ("unstable" if grew else "stable"), (
            "unstable" if r >= 1.0 else "stable")
        agree += observed == predicted
        print(f"delay {delay:.2f} s: rho = {r:.4f} (predicted {predicted}), "
              f"co-simulation {observed} ({result.status})")
    print(f"{agree} of {len(DELAYS)} delays agree with the theory")


if __name__ == "__main__":
    main()
