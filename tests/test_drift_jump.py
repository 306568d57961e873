"""The shipped drift-jump scenarios against the analysis: the lean sensor's drift jumps mid-run
(an event sets the plant's tunable ``gyro_drift``).

* ``modified_drift_jump``: the modified law starts at the intercept of a 0.03 rad drift
  (upright, straight); at t = 20 s the drift becomes -0.02 rad and c0~ re-converges to the
  new equilibrium intercept -c1 drift = -0.08 rad (:func:`loop_equilibrium`), the error
  decaying as the slowest pair of eigenvalues of the sampled loop about it
  (:func:`closed_loop_matrix` at h = 10 ms, servo included).
* ``linear_drift_jump``: the linear law runs straight until the drift jumps from 0 to
  0.03 rad at t = 10 s; then it does not return to straight running but settles into the
  drift's relative equilibrium (:func:`equilibria` with intercept c0 + c1 drift): the lean,
  the steer and the heading rate of its circle.

Both loops give the same rows bit for bit; the row at the event's time already shows the new
drift in ``theta_measured`` (the event is set before the exchange of its point).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from cosim import load_scenario, resolve_scenario, simulate
from fmu_controller.laws import ControlLaw
from fmu_plant.analysis.sampled_loop import closed_loop_matrix, loop_equilibrium, loop_model
from fmu_plant.analysis.stability import equilibria
from fmu_plant.model.params import paper
from fmu_plant.model.whipple import Bicycle

pytestmark = pytest.mark.usefixtures("project_fmu_cache")


def _runs(name):
    scenario = load_scenario(resolve_scenario(name))
    runs = [simulate(scenario, loop=loop) for loop in ("python", "compiled")]
    assert [r.status for r in runs] == ["ok", "ok"], [r.reason for r in runs]
    assert runs[0].data.tobytes() == runs[1].data.tobytes()
    return scenario, runs[1]


def _event(scenario):
    (event,) = scenario.events
    (setting,) = event.settings
    assert (setting.component, setting.variable) == ("plant", "gyro_drift")
    return event.at, setting.value


def _law(scenario) -> ControlLaw:
    start = scenario.components["controller"].start
    return ControlLaw(**{k: v for k, v in start.items() if k != "theta_measured"})


def test_the_modified_law_re_converges_to_the_new_intercept():
    scenario, r = _runs("modified_drift_jump")
    at, drift = _event(scenario)
    before = scenario.components["plant"].start["gyro_drift"]
    law, bike = _law(scenario), Bicycle(paper())
    t, c0, theta = r["time"], r["controller.intercept"], r["plant.theta"]
    k = int(np.searchsorted(t, at - 1e-9))
    # up to the event: the equilibrium of the old drift, exactly
    assert np.all(c0[:k] == -law.c1 * before) and np.all(theta[:k] == 0.0)
    measured = r["plant.theta_measured"]
    assert (measured[k - 1], measured[k]) == (before, drift)  # the row of t = 20 s
    target = loop_equilibrium(bike, law, drift).intercept
    assert target == pytest.approx(-law.c1 * drift, abs=1e-15)  # -0.08 rad
    # after 70 s: the slowest mode (-0.365 1/s, below) leaves ~1e-10 rad of the error of
    # ~5e-3 rad where the adaptation leaves its saturation (t ~ 35 s)
    assert c0[-1] == pytest.approx(target, abs=1e-9)
    assert np.max(np.abs(theta[t >= 80.0])) < 1e-8
    assert np.max(np.abs(theta)) > 0.1  # after a real transient
    # the decay: log |c0~ - target| at its extrema between 45 and 90 s falls at the rate of
    # the sampled loop's slowest eigenvalues, and they alternate at its frequency
    A, B, C = loop_model(bike, law, drift=drift)
    rates = np.log(np.linalg.eigvals(closed_loop_matrix(A, B, C, law, 0.01)).astype(complex))
    slowest = max(rates / 0.01, key=lambda z: z.real)  # -0.3647 +- 0.6248 i 1/s
    late = t >= 45.0
    error, tt = c0[late] - target, t[late]
    crossings = np.where(np.diff(np.sign(error)) != 0)[0]
    extrema = [a + np.argmax(np.abs(error[a:b])) for a, b in itertools.pairwise(crossings)]
    assert len(extrema) >= 6
    rate = np.polyfit(tt[extrema], np.log(np.abs(error[extrema])), 1)[0]
    assert rate == pytest.approx(slowest.real, rel=1e-3)  # measured -0.36476
    half_period = np.mean(np.diff(tt[crossings]))
    assert half_period == pytest.approx(np.pi / abs(slowest.imag), rel=5e-3)  # 5.03 s


def test_the_linear_law_circles_after_the_jump():
    scenario, r = _runs("linear_drift_jump")
    at, drift = _event(scenario)
    law, bike = _law(scenario), Bicycle(paper())
    t, theta, delta = r["time"], r["plant.theta"], r["plant.delta"]
    # straight before the jump: the initial lean decayed (slowest eigenvalue -1.2 1/s)
    assert np.max(np.abs(theta[(t >= at - 1.0) & (t < at - 1e-9)])) < 1e-5
    k = int(np.searchsorted(t, at - 1e-9))
    offset = r["plant.theta_measured"] - theta
    assert (offset[k - 1], offset[k]) == (0.0, drift)
    turn = equilibria(bike, law.c0 + law.c1 * drift, law.c1, law.omega0)[0]
    assert turn.stable and turn.theta == pytest.approx(-0.1084, abs=1e-4)
    # 20 s after the jump the slowest mode (-1.20 1/s) leaves < 1e-11 rad; the plant's
    # equilibrium is the analysis' (RK4 and the zero-order hold keep a steady state exact)
    assert theta[-1] == pytest.approx(turn.theta, abs=1e-9)
    assert delta[-1] == pytest.approx(turn.delta, abs=1e-9)
    # not straight: the heading turns at v / R, v = R_r omega0 (no pitch rate in a steady turn)
    late = t >= at + 15.0
    psi_rate = np.polyfit(t[late], r["plant.psi"][late], 1)[0]
    assert psi_rate == pytest.approx(turn.curvature * paper().R_r * law.omega0, rel=1e-6)
    assert 1.0 / turn.curvature == pytest.approx(2.92, abs=0.01)  # m, the circle's radius
