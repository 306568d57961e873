"""The co-simulation against the theory: first-order convergence of the zero-order-hold
coupling to the monolithic reference, and stability over (step, delay) against the
sampled-data prediction of fmu_plant.analysis.sampled_loop."""

import numpy as np
import pytest
from conftest import CLOSED_LOOP_CONNECTIONS

from cosim import load_scenario, simulate, studies
from fmu_controller.laws import ControlLaw
from fmu_plant.analysis.monolithic import simulate_monolithic
from fmu_plant.model.params import get_parameters
from fmu_plant.model.whipple import Bicycle

C1, OMEGA0, DRIFT, THETA0 = -4.0, 7.0, 0.03, 0.02

#: linear law straight running at omega0 = 7 rad/s with a gyro drift (the loop settles into
#: the drift's steady turn); the steer rate limit is lifted (the theory has none)
SCENARIO = f"""\
description = "linear law, omega0 = 7, drift 0.03 rad, no steer rate limit"

[components.plant]
type = "plant"
start = {{ theta0 = {THETA0}, gyro_drift = {DRIFT}, steer_rate_limit = 1e6 }}

[components.controller]
type = "controller"
start = {{ law = "linear", c1 = {C1}, c0 = 0.0, omega0 = {OMEGA0} }}

{CLOSED_LOOP_CONNECTIONS}
[experiment]
stop = 3.0
step = 0.01
coupling = "feedthrough"

[outputs]
variables = ["plant.theta", "plant.delta", "controller.intercept", "plant.fallen"]
"""


@pytest.fixture(scope="module")
def scenario(tmp_path_factory):
    path = tmp_path_factory.mktemp("convergence") / "drift_straight.toml"
    path.write_text(SCENARIO)
    return path


def test_zero_order_hold_converges_at_first_order(scenario):
    """max |theta_cosim - theta_monolithic| over 3 s falls like h (ZOH of the steer command)."""
    bike = Bicycle(get_parameters("paper"))
    steps = [0.04, 0.02, 0.01, 0.005]
    errors = []
    for h in steps:
        result = simulate(load_scenario(scenario, {"experiment.step": h}))
        assert result.status == "ok", result.reason
        t = result["time"]
        ref = simulate_monolithic(bike, ControlLaw("linear", c1=C1, c0=0.0, omega0=OMEGA0),
                                  drift=DRIFT, theta0=THETA0, t_end=float(t[-1]), t_eval=t)
        errors.append(float(np.max(np.abs(result["plant.theta"] - ref["theta"]))))
    slope = np.polyfit(np.log(steps), np.log(errors), 1)[0]
    assert 0.8 <= slope <= 1.2, (slope, errors)
    assert errors[-1] < 2e-3  # and it is small: the reference is the same loop
    assert np.all(np.diff(errors) < 0.0)


@pytest.mark.slow
def test_latency_map_matches_the_sampled_data_prediction(scenario):
    """steps {10, 50} ms x delays {0, 0.1, 0.3} s: the co-simulation's classification equals
    the prediction (rho < 1) in every cell not adjacent to the predicted boundary."""
    rows, info = studies.latency_sweep(scenario, [0.01, 0.05], [0.0, 0.1, 0.3], workers=2,
                                     fixed={"experiment.stop": 4.0}, progress=False)
    assert info["extra_delay_steps"] == {0.01: 0, 0.05: 0}  # feedthrough: no implicit delay
    # the drift's steady turn: a regression pin of this code's equilibrium (validated by the
    # equilibrium tests of test_stability.py, not a published value)
    assert info["theta_eq"] == pytest.approx(-0.108, abs=2e-3)
    assert len(rows) == 6
    away = [r for r in rows if not r["near_boundary"]]
    assert {r["predicted"] for r in away} == {"stable", "unstable"}  # both classes tested
    for r in away:
        assert r["observed"] == r["predicted"], r
    rho = {(r["step"], r["delay"]): r["rho"] for r in rows}
    assert rho[(0.01, 0.0)] < 1.0 < rho[(0.05, 0.3)]


@pytest.mark.slow
def test_latency_map_of_the_modified_law_from_its_equilibrium(scenario):
    """Law 'modified' (the intercept adapts to the drift), started at the equilibrium the
    theory linearises about with the lean perturbed by 0.01 rad; cells far from rho = 1.
    8 s runs: the stable cell's rate (ln(rho) / h = -0.39 1/s) is resolved over the fitted
    4 s (margin ln(2) / 4 s = 0.17 1/s; over 3 s runs it would be undecided)."""
    fixed = {"components.controller.start.law": "modified",
             "components.controller.start.eps": 0.01,
             "components.controller.start.delta1": 0.05,
             "components.controller.start.c0": -0.1, "experiment.stop": 8.0}
    rows, info = studies.latency_sweep(scenario, [0.05], [0.0, 0.3], workers=2, fixed=fixed,
                                     progress=False, perturbation=0.01)
    theta_eq, _, c0_eq = studies.equilibrium(info["params"])
    assert abs(theta_eq) < 1e-9  # delta_star = 0: straight running
    assert c0_eq == pytest.approx(-C1 * DRIFT)  # the intercept cancels the drift
    assert info["overrides"]["components.controller.start.c0"] == pytest.approx(c0_eq)
    assert [r["initial_abs_dev"] for r in rows] == pytest.approx([0.01, 0.01])
    assert [(r["predicted"], r["observed"]) for r in rows] == [("stable", "stable"),
                                                                ("unstable", "unstable")]
    assert rows[0]["rho"] < 0.99 and rows[1]["rho"] > 1.1


def test_jacobi_adds_one_step_of_loop_delay(scenario):
    sc = load_scenario(scenario, {"experiment.coupling": "jacobi"})
    assert studies.implicit_delay_steps(sc) == 1
    assert studies.implicit_delay_steps(load_scenario(scenario)) == 0
