"""The effective loop latency of a multi-rate loop (cosim.loop_latencies) against numbers
derived by hand and against the age measured in the real co-simulation.

Plant at h = 10 ms, linear-law controller at 4 h, a 20 ms delay on the steer command.  By
hand: under feedthrough the controller samples the plant's current lean at its steps and holds
its command for 4 h, so the plant steps with a lean up to (4 - 1) h old, plus the delay:
0.03 + 0.02 = 0.05 s.  Under Jacobi the command read at the controller's steps was computed
before the new lean was set, 4 h old, and the commands read in between were refreshed after
it (1, 2, 3 h old): 0.04 + 0.02 = 0.06 s.  Gauss-Seidel with the controller first is the
feedthrough case; plant first: the controller reads the lean at the end of the plant's step
(1 h ahead) and the plant gets the command of the controller's previous step, 4 h earlier:
ages 3, 0, 1, 2 h, again 0.03 + 0.02 = 0.05 s.

Measured: with c0 = 0 the linear law sends steer = c1 theta_measured exactly, so the lean each
plant step used is found by equality in the recorded columns.
"""

from __future__ import annotations

import pytest
from conftest import CLOSED_LOOP_CONNECTIONS

from cosim import load_scenario, loop_latencies, simulate

H, N, DELAY, C1 = 0.01, 4, 0.02, -4.0

SCENARIO = f"""\
[components.plant]
type = "plant"
start = {{ theta0 = 0.05, integrator = "rk4" }}

[components.controller]
type = "controller"
start = {{ law = "linear", c1 = {C1}, c0 = 0.0, omega0 = 7.0 }}
step_multiple = {N}

{CLOSED_LOOP_CONNECTIONS}
[experiment]
stop = 0.4
step = {H}

[outputs]
variables = ["plant.theta_measured", "plant.steer_command"]
"""

STEER_DELAY = {"connections.1.delay": DELAY}  # controller.steer_command -> plant.steer_command

pytestmark = pytest.mark.usefixtures("project_fmu_cache")


def measured_ages(res, warm=12) -> list[int]:
    """Age (steps) of the lean behind the steer command each plant step used, from row warm on."""
    theta, steer = res["plant.theta_measured"], res["plant.steer_command"]
    ages = []
    for k in range(warm, len(theta) - 1):
        lags = [j for j in range(warm) if C1 * theta[k - j] == steer[k]]
        assert len(lags) == 1, (k, lags)
        ages.append(lags[0])
    return ages


@pytest.mark.parametrize("coupling, order, latency, ages", [
    ("feedthrough", None, 0.05, [4, 5, 2, 3]),
    ("jacobi", None, 0.06, [4, 5, 6, 3]),
    ("gauss-seidel", ["controller", "plant"], 0.05, [4, 5, 2, 3]),
    ("gauss-seidel", ["plant", "controller"], 0.05, [3, 4, 5, 2]),
])
def test_multi_rate_loop_latency(tmp_path, coupling, order, latency, ages):
    path = tmp_path / "multi_rate.toml"
    path.write_text(SCENARIO)
    overrides = {"experiment.coupling": coupling, **STEER_DELAY}
    if order:
        overrides["experiment.order"] = order
    scenario = load_scenario(path, overrides)
    assert loop_latencies(scenario) == {"plant -> controller -> plant": pytest.approx(latency)}
    res = simulate(scenario)
    assert res.status == "ok" and res.loop_latency == pytest.approx(latency)
    got = measured_ages(res)
    assert got[:4] == ages and got == ages * (len(got) // 4) + ages[:len(got) % 4]
    assert max(got) * H == pytest.approx(latency)


def test_single_rate_loop_latency_is_the_delay(tmp_path):
    path = tmp_path / "single_rate.toml"
    path.write_text(SCENARIO.replace(f"step_multiple = {N}", "step_multiple = 1"))
    assert loop_latencies(load_scenario(path, STEER_DELAY)) == {
        "plant -> controller -> plant": pytest.approx(DELAY)}
    jacobi = load_scenario(path, {"experiment.coupling": "jacobi", **STEER_DELAY})
    assert loop_latencies(jacobi) == {"plant -> controller -> plant": pytest.approx(DELAY + H)}
