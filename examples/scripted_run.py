"""A scripted run of the main job: the modified law cancels the lean-sensor drift.

Runs ``modified_straight`` for 30 s with two gyro drifts and prints, for each, the final
intercept c0~ of the controller against the value that cancels the drift, -c1 drift (rad),
and the final lean (rad).  Run: ``python examples/scripted_run.py``.
"""

from cosim import load_scenario, resolve_scenario, simulate


def main() -> None:
    path = resolve_scenario("modified_straight")
    for drift in (0.01, 0.03):
        scenario = load_scenario(path, {"experiment.stop": 30.0,
                                        "components.plant.start.gyro_drift": drift})
        c1 = scenario.components["controller"].start["c1"]
        result = simulate(scenario)
        print(f"drift {drift} rad: {result.status}, final intercept "
              f"{result['controller.intercept'][-1]:.6f} rad (cancelling: {-c1 * drift:.6f}), "
              f"final lean {result['plant.theta'][-1]:.2e} rad")


if __name__ == "__main__":
    main()
