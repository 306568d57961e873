"""The coupling schemes and the Python stepping loop (cosim.engine.coupling) against values
written out by hand: the points of the loop and how a failure or a SIGINT ends it, the
failures of a step and of a call, a batch of delayed and undelayed inputs under Jacobi, and a
Gauss-Seidel component that nothing reads."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import probe_loop
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2Discard, fmi2Error, fmi2Fatal

from cosim import load_scenario, simulate
from cosim.engine.coupling import call_failure, run, step, step_failure
from cosim.engine.model import Experiment, RunFailure
from cosim.engine.results import Result

pytestmark = pytest.mark.usefixtures("project_fmu_cache")


class _Points:
    """A scheme that records its points; RunFailure at point ``fail_at``, SIGINT after
    ``hit_at``; no events."""

    events, instances = (), {}

    def __init__(self, sigint, fail_at: int = -1, hit_at: int = -1):
        self.sigint, self.fail_at, self.hit_at = sigint, fail_at, hit_at
        self.points: list[tuple[int, float, bool]] = []

    def point(self, k: int, t: float, last: bool) -> None:
        self.points.append((k, t, last))
        if k == self.fail_at:
            raise RunFailure("it failed", t + 0.125)
        self.sigint.hit = k == self.hit_at


class _Sigint:
    hit = False
    name = "SIGINT"


def _loop(fail_at: int = -1, hit_at: int = -1) -> tuple[list, Result]:
    """The points of ``run`` over [0.5, 1.5] s by 0.25 s, and the result it wrote."""
    scheme = _Points(_Sigint(), fail_at, hit_at)
    result = Result(data=np.empty((0, 1)), scenario="s", overrides={}, coupling="jacobi",
                    step=0.25, delays={}, loops={})
    run(scheme, Experiment(0.5, 1.5, 0.25, "jacobi", ()), result, scheme.sigint)
    return scheme.points, result


def test_the_loop_visits_every_point_the_last_without_steps():
    points, result = _loop()
    assert points == [(0, 0.5, False), (1, 0.75, False), (2, 1.0, False), (3, 1.25, False),
                      (4, 1.5, True)]
    assert (result.status, result.reason, result.fail_time) == ("ok", "", None)


def test_a_failure_ends_the_loop_with_its_reason_and_time():
    points, result = _loop(fail_at=2)
    assert [p[0] for p in points] == [0, 1, 2]
    assert (result.status, result.reason, result.fail_time) == ("failed", "it failed", 1.125)


def test_a_sigint_ends_the_loop_after_the_point():
    points, result = _loop(hit_at=1)
    assert [p[0] for p in points] == [0, 1]
    assert (result.status, result.reason, result.fail_time) == (
        "interrupted", "interrupted (SIGINT) at t = 0.75 s", 0.75)
    points, result = _loop(hit_at=4)  # at the last point: the run is complete
    assert len(points) == 5 and result.status == "ok"


class _Component:
    """What coupling.step needs of an Instance: a name, a step multiple, messages, a fall."""

    def __init__(self, n: int = 1, status: int | None = None, falls: bool = False,
                 terminates: bool = False):
        self.name, self.N, self.fatal = "probe", n, False
        self.status, self.falls, self.terminates = status, falls, terminates
        self.steps: list[tuple[float, float]] = []
        self.n_messages = 3

    def do_step(self, t: float, h: float) -> None:
        self.steps.append((t, h))
        if self.status is not None:
            raise FMICallException("fmi2DoStep", self.status)

    def stop_rule(self) -> str | None:
        return "fallen" if self.falls else None

    def terminated(self) -> bool:
        return self.terminates

    def last_error(self, since: int = -1) -> str:
        return f"its message (since {since})"


def test_step_is_one_do_step_over_n_steps_from_t_k():
    comp = _Component(n=3)
    step(comp, 4, 0.5, 0.25)
    assert comp.steps == [(0.5 + 4 * 0.25, 0.75)]


@pytest.mark.parametrize("status, falls, reason, time", [
    (None, True, "probe fell (fallen = true) in the step from t = 1.5 s", 2.25),
    (fmi2Discard, True,
     "probe fell (fallen = true) in the step from t = 1.5 s: its message (since 3)", 2.25),
    (fmi2Error, False,
     "probe: doStep from t = 1.5 s (h = 0.75 s) failed with status 3: its message (since 3)",
     1.5),
])
def test_a_failed_step_names_the_component_time_and_status(status, falls, reason, time):
    comp = _Component(n=3, status=status, falls=falls)
    with pytest.raises(RunFailure) as info:
        step(comp, 4, 0.5, 0.25)
    assert (info.value.reason, info.value.time) == (reason, time)
    direct = step_failure(comp, 4, 0.5, 0.25, 3, status, "fallen" if falls else None)
    assert (direct.reason, direct.time) == (reason, time)


@pytest.mark.parametrize("status, terminates, reason, time", [
    (fmi2Discard, True, ("probe terminated the simulation (doStep fmi2Discard, "
                         "fmi2Terminated) in the step from t = 1.5 s: its message (since 3)"),
     2.25),
    (fmi2Discard, False,
     "probe: doStep from t = 1.5 s (h = 0.75 s) failed with status 2: its message (since 3)",
     1.5),
    (fmi2Error, True,  # fmi2Terminated is asked only after fmi2Discard
     "probe: doStep from t = 1.5 s (h = 0.75 s) failed with status 3: its message (since 3)",
     1.5),
])
def test_a_discarded_step_of_a_terminated_component_ends_at_its_end(status, terminates, reason,
                                                                     time):
    comp = _Component(n=3, status=status, terminates=terminates)
    with pytest.raises(RunFailure) as info:
        step(comp, 4, 0.5, 0.25)
    assert (info.value.reason, info.value.time) == (reason, time)


@pytest.mark.parametrize("fatal, status, after", [
    (False, fmi2Error, False), (False, fmi2Fatal, True), (True, fmi2Error, True)])
def test_a_failed_call_marks_a_fatal_component(fatal, status, after):
    comp = _Component()
    comp.fatal = fatal
    failure = call_failure(comp, status, 0.25)
    assert comp.fatal is after
    assert failure.reason == (f"probe: an FMI call at t = 0.25 s failed with status {status}: "
                              "its message (since -1)")
    assert failure.time == 0.25


LOOP = """
[components.plant]
type = "plant"
start = { theta0 = 0.02, gyro_drift = 0.02, steer_noise_std = 0.001, seed = 3 }
[components.controller]
type = "controller"
start = { law = "linear", c1 = -4.0, c0 = 0.0, omega0 = 7.0 }
[[connections]]
from = "plant.theta_measured"
to = "controller.theta_measured"
delay_steps = 2
[[connections]]
from = "plant.delta_measured"
to = "controller.delta_measured"
[[connections]]
from = "controller.steer_command"
to = "plant.steer_command"
[[connections]]
from = "controller.wheel_speed_command"
to = "plant.wheel_speed_command"
[experiment]
stop = 0.2
step = 0.01
"""


@pytest.mark.parametrize("coupling", ["jacobi", "feedthrough"])
def test_delayed_and_undelayed_inputs_of_one_receiver(tmp_path, coupling):
    """controller.theta_measured two samples late (the initial value first), its
    delta_measured at once; under Jacobi both are set in one batch."""
    path = tmp_path / "mixed.toml"
    path.write_text(LOOP)
    res = simulate(load_scenario(path, {"experiment.coupling": coupling}), loop="python")
    assert res.status == "ok" and len(res) == 21
    src, dst = res["plant.theta_measured"], res["controller.theta_measured"]
    np.testing.assert_array_equal(dst[2:], src[:-2])
    np.testing.assert_array_equal(dst[:2], [src[0], src[0]])
    np.testing.assert_array_equal(res["controller.delta_measured"], res["plant.delta_measured"])
    assert np.ptp(res["plant.delta_measured"]) > 1e-3  # the steer noise: distinct samples
    compiled = simulate(load_scenario(path, {"experiment.coupling": coupling}), loop="compiled")
    np.testing.assert_array_equal(res.data, compiled.data)


def test_gauss_seidel_with_a_component_that_nothing_reads(tmp_path, probe_fmu):
    """The probe only receives the lean (its outputs are neither recorded nor connected);
    visited first, it gets the plant's output at the end of the plant's previous step."""
    path = tmp_path / "sink.toml"
    path.write_text(probe_loop(probe_fmu, {}, in_loop=False, coupling="gauss-seidel",
                               outputs=["plant.theta_measured", "probe.u"], stop=0.1))
    res = simulate(load_scenario(path), loop="python")
    assert res.status == "ok" and len(res) == 11
    np.testing.assert_array_equal(res["probe.u"], res["plant.theta_measured"])
    assert len(np.unique(res["probe.u"])) == 11


@pytest.mark.parametrize("coupling", ["feedthrough", "jacobi"])
def test_every_component_at_twice_the_step(tmp_path, coupling):
    """Both components step every second point (2 h): the rows hold in pairs, the same rows
    as the compiled loop's."""
    path = tmp_path / "slow.toml"
    path.write_text(LOOP)
    overrides = {"experiment.coupling": coupling, "components.plant.step_multiple": 2,
                 "components.controller.step_multiple": 2}
    res = simulate(load_scenario(path, overrides), loop="python")
    assert res.status == "ok" and len(res) == 21
    theta = res["plant.theta"]
    np.testing.assert_array_equal(theta[0:20:2], theta[1:20:2])
    assert len(np.unique(theta)) == 11
    compiled = simulate(load_scenario(path, overrides), loop="compiled")
    np.testing.assert_array_equal(res.data, compiled.data)
