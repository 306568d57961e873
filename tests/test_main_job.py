"""The main job as shipped: ``bikefmu run modified_straight`` cancels the lean-sensor drift.

The modified law's intercept c0~ adapts until the commanded steer c1 (theta + drift) + c0~ is
delta_star = 0 at upright, i.e. c0~ -> -c1 drift, and the lean returns to 0 (the bicycle runs
straight despite the drift); the linear law with the same drift keeps turning.
"""

from __future__ import annotations

import numpy as np
import pytest

from cosim import load_scenario, resolve_scenario, simulate

pytestmark = pytest.mark.usefixtures("project_fmu_cache")


@pytest.fixture(scope="module")
def shipped():
    return load_scenario(resolve_scenario("modified_straight"))


def test_the_shipped_scenario_cancels_the_drift(shipped):
    plant, law = shipped.components["plant"].start, shipped.components["controller"].start
    drift, c1 = plant["gyro_drift"], law["c1"]
    assert drift != 0.0 and law["law"] == "modified"
    result = simulate(shipped)
    assert result.status == "ok" and result["time"][-1] == pytest.approx(60.0)
    t, c0, theta = result["time"], result["controller.intercept"], result["plant.theta"]
    assert c0[0] == law["c0"]
    assert c0[-1] == pytest.approx(-c1 * drift, abs=1e-6)  # 0.12 rad
    last = t >= 50.0
    assert np.max(np.abs(theta[last])) < 1e-4  # upright again
    assert np.max(np.abs(result["plant.delta"][last])) < 1e-4  # straight
    assert np.max(np.abs(theta)) > 0.05  # after a real transient


def test_the_linear_law_with_the_same_drift_keeps_turning(shipped):
    result = simulate(load_scenario(shipped.path, {"components.controller.start.law": "linear",
                                                   "components.controller.start.c0": 0.0}))
    theta = result["plant.theta"][result["time"] >= 50.0]
    assert result.status == "ok"
    assert np.min(np.abs(theta)) > 0.01  # a steady lean: a circle, the drift not cancelled
