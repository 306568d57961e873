"""Scenario events (``[[events]]``): values set during a run at a communication point.

* The loader refuses a bad event up front, with one line naming the key and what is allowed.
* Both stepping loops set the events of t_k at the start of point k, before its exchange:
  the row at t_k shows them, the rows of the two loops are equal bit for bit, under every
  coupling and with a multi-rate component; a value the FMU refuses fails the run there.
* The CSV header lists the events; overrides (``--set``, ``load_scenario``) reach them.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import CLOSED_LOOP_CONNECTIONS, read_sidecar

from cosim import load_scenario, simulate, write_csv
from cosim.engine.model import ScenarioError
from cosim.project import PLANT, project_fmu

pytestmark = pytest.mark.usefixtures("project_fmu_cache")

LOOP = f"""\
description = "closed loop, events"

[components.plant]
type = "{{plant}}"
start = {{{{ theta0 = 0.02, gyro_drift = 0.0, integrator = "rk4", max_substep = 0.0025 }}}}
step_multiple = {{multiple}}

[components.controller]
type = "{{controller}}"
start = {{{{ law = "modified", c1 = -4.0, c0 = 0.0, omega0 = 7.0, eps = 0.01, delta1 = 0.05 }}}}

{CLOSED_LOOP_CONNECTIONS}
[experiment]
stop = 2.0
step = 0.01
coupling = "{{coupling}}"
stop_when = ["plant.fallen"]

{{events}}
"""
DRIFT_JUMP = """\
[[events]]
at = 0.5
set = { "plant.gyro_drift" = -0.02, "plant.noise_std" = 0.001 }

[[events]]
at = 1.0
set = { controller = { c1 = -3.0, eps = 0.05 }, plant = { steer_rate_limit = 0.5 } }
"""


def _scenario(tmp_path, events=DRIFT_JUMP, coupling="feedthrough", multiple=1,
              plant="plant", controller="controller", overrides=None):
    path = tmp_path / "events.toml"
    path.write_text(LOOP.format(events=events, coupling=coupling, multiple=multiple,
                                plant=plant, controller=controller))
    return load_scenario(path, overrides)


def _error(tmp_path, events, **kwargs) -> str:
    with pytest.raises(ScenarioError) as info:
        _scenario(tmp_path, events, **kwargs)
    text = str(info.value)
    assert "\n" not in text
    return text.split(": ", 1)[1]


def test_the_events_are_loaded_in_time_order(tmp_path):
    scenario = _scenario(tmp_path, DRIFT_JUMP.replace("at = 1.0", "at = 0.25"))
    assert [(e.index, e.at, e.k) for e in scenario.events] == [(1, 0.25, 25), (0, 0.5, 50)]
    assert [(s.component, s.variable, s.value) for s in scenario.events[0].settings] == [
        ("controller", "c1", -3.0), ("controller", "eps", 0.05),
        ("plant", "steer_rate_limit", 0.5)]
    assert str(scenario.events[1]) == ("t = 0.5 s: plant.gyro_drift = -0.02, "
                                       "plant.noise_std = 0.001")


@pytest.mark.parametrize("events, message", [
    ("[[events]]\nat = 0.5\nset = { \"plant.max_substep\" = 0.001 }",
     ("events[0].set.plant.max_substep: plant.max_substep is a fixed parameter: it cannot "
     "change after initialization; allowed: the tunable parameters and unconnected inputs of "
     "plant (steer_torque_input, drive_torque, actuator_frequency, actuator_damping, "
     "steer_rate_limit, steer_travel, gyro_drift, noise_std, bias_walk_std, steer_noise_std, "
     "fall_angle)")),
    ("[[events]]\nat = 0.5\nset = { \"controller.law\" = \"linear\" }",
     "events[0].set.controller.law: controller.law is a fixed parameter"),
    ("[[events]]\nat = 0.5\nset = { \"plant.theta\" = 0.1 }",
     "events[0].set.plant.theta: plant.theta is an output; allowed: the tunable parameters"),
    ("[[events]]\nat = 0.5\nset = { \"plant.steer_command\" = 0.1 }",
     ("events[0].set.plant.steer_command: plant.steer_command is fed by connections[1] "
     "(controller.steer_command -> plant.steer_command): its value comes from the source at "
     "every point")),
    ("[[events]]\nat = 0.5\nset = { \"sensor.gyro_drift\" = 0.1 }",
     "events[0].set.sensor.gyro_drift: unknown component 'sensor'"),
    ("[[events]]\nat = 0.5\nset = { \"plant.gyro_drit\" = 0.1 }",
     ("events[0].set.plant.gyro_drit: plant (BicyclePlant) has no variable 'gyro_drit' (did you "
     "mean 'gyro_drift'?)")),
    ("[[events]]\nat = 0.505\nset = { \"plant.gyro_drift\" = 0.1 }",
     ("events[0].at: 0.505 s is not allowed; allowed: a communication point start + k step in "
     "[0.0, 2.0] s (step 0.01 s); nearest: 0.5 or 0.51")),
    ("[[events]]\nat = 2.5\nset = { \"plant.gyro_drift\" = 0.1 }",
     ("events[0].at: 2.5 s is not allowed; allowed: a communication point start + k step in "
     "[0.0, 2.0] s (step 0.01 s); nearest: 2.0")),
    ("[[events]]\nat = -0.01\nset = { \"plant.gyro_drift\" = 0.1 }",
     "events[0].at: -0.01 s is not allowed"),
    ("[[events]]\nat = 0.5\nset = { \"plant.noise_std\" = -1.0 }",
     ("events[0].set.plant.noise_std: noise_std = -1.0 rad is out of range: must be finite "
     "and >= 0")),
    ("[[events]]\nat = 0.5\nset = { \"controller.eps\" = 0.0 }",
     ("events[0].set.controller.eps: eps = 0.0 is out of range; allowed: finite and > 0 for "
     "law 'modified'")),
    ("[[events]]\nat = 0.5\nset = { \"plant.gyro_drift\" = \"high\" }",
     ("events[0].set.plant.gyro_drift: 'high' has the wrong type: gyro_drift is Real, expected "
     "a number")),
    ("[[events]]\nat = 0.5\nset = { \"plant.gyro_drift\" = nan }",
     "events[0].set.plant.gyro_drift: nan is not allowed"),
    ("[[events]]\nat = 0.5\nset = { \"plant.gyro_drift\" = 0.1, plant = { gyro_drift = 0.2 } }",
     "events[0].set.plant.gyro_drift: plant.gyro_drift is set twice in this event"),
    ("[[events]]\nat = 0.5\nset = {}", "events[0].set: no values"),
    ("[[events]]\nset = { \"plant.gyro_drift\" = 0.1 }", "events[0].at: missing"),
    ("[[events]]\nat = 0.5\nvalue = 1\nset = { \"plant.gyro_drift\" = 0.1 }",
     "events[0].value: unknown key; allowed: at, set"),
])
def test_bad_events_are_one_line_naming_the_key(tmp_path, events, message):
    assert _error(tmp_path, events).startswith(message)
    assert _error(tmp_path, "", overrides={"events": 3}) == (
        "events: expected an array of tables ([[events]])")


def test_a_later_event_is_checked_with_the_earlier_values(tmp_path):
    """law 'linear' allows eps = 0; the range of a controller's value is its law's."""
    events = "[[events]]\nat = 0.5\nset = { \"controller.eps\" = 0.0 }"
    scenario = _scenario(tmp_path, events, overrides={"components.controller.start.law":
                                                      "linear"})
    assert scenario.events[0].settings[0].value == 0.0


def _rows(result):
    return result.data.tobytes()


@pytest.mark.parametrize("coupling, multiple", [("feedthrough", 1), ("jacobi", 1),
                                                ("gauss-seidel", 1), ("feedthrough", 2)])
def test_both_loops_set_the_events_before_the_exchange_of_their_point(tmp_path, coupling,
                                                                      multiple):
    scenario = _scenario(tmp_path, coupling=coupling, multiple=multiple)
    python, compiled = (simulate(scenario, loop=loop) for loop in ("python", "compiled"))
    assert python.status == compiled.status == "ok", (python.reason, compiled.reason)
    assert _rows(python) == _rows(compiled)
    plain = simulate(_scenario(tmp_path, events="", coupling=coupling, multiple=multiple))
    t = python["time"]
    k = int(np.searchsorted(t, 0.5 - 1e-9))
    assert t[k] == 0.5
    assert np.array_equal(plain.data[:k], python.data[:k])  # the same run up to the event
    offset = python["plant.theta_measured"] - python["plant.theta"]
    assert offset[k - 1] == 0.0 and offset[k] == -0.02  # no noise drawn before the next step
    assert not np.array_equal(plain.data[k:], python.data[k:])


def test_an_idle_component_takes_an_event_at_its_next_step(tmp_path):
    """The plant steps every 2 points: the drift set at t = 0.51 s (it is idle) is in its
    outputs from its step at t = 0.52 s on; both loops alike."""
    events = "[[events]]\nat = 0.51\nset = { \"plant.gyro_drift\" = -0.02 }"
    scenario = _scenario(tmp_path, events, multiple=2)
    python, compiled = (simulate(scenario, loop=loop) for loop in ("python", "compiled"))
    assert _rows(python) == _rows(compiled)
    t = python["time"]
    k = int(np.searchsorted(t, 0.51 - 1e-9))
    offset = python["plant.theta_measured"] - python["plant.theta"]
    assert (offset[k], offset[k + 1]) == (0.0, -0.02)


def test_the_sidecar_lists_the_events(tmp_path):
    csv = write_csv(simulate(_scenario(tmp_path)), tmp_path / "events.csv")
    assert read_sidecar(csv)["events"] == [
        "t = 0.5 s: plant.gyro_drift = -0.02, plant.noise_std = 0.001",
        "t = 1.0 s: controller.c1 = -3.0, controller.eps = 0.05, plant.steer_rate_limit = 0.5"]


def test_events_by_overrides(tmp_path):
    added = {"events": [{"at": 0.3, "set": {"plant.gyro_drift": 0.01}}]}
    scenario = _scenario(tmp_path, events="", overrides=added)
    assert str(scenario.events[0]) == "t = 0.3 s: plant.gyro_drift = 0.01"
    moved = _scenario(tmp_path, overrides={"events.1.at": 0.7})
    assert [e.at for e in moved.events] == [0.5, 0.7]


def test_an_unconnected_input_is_set_and_stays(tmp_path):
    """A plant alone: its steer command set at t = 0.2 s, recorded from that row on."""
    path = tmp_path / "alone.toml"
    path.write_text('description = "plant alone"\n[components.plant]\ntype = "plant"\n'
                    'start = { integrator = "rk4", wheel_speed_command = 7.0 }\n'
                    '[experiment]\nstop = 0.5\nstep = 0.01\n'
                    '[[events]]\nat = 0.2\nset = { "plant.steer_command" = 0.05 }\n')
    results = [simulate(load_scenario(path), loop=loop) for loop in ("python", "compiled")]
    assert _rows(results[0]) == _rows(results[1])
    r = results[0]
    command, delta, t = r["plant.steer_command"], r["plant.delta"], r["time"]
    assert np.all(command[t < 0.2 - 1e-9] == 0.0) and np.all(command[t > 0.2 - 1e-9] == 0.05)
    assert np.all(delta[t < 0.2 + 1e-9] == 0.0) and delta[-1] > 0.01


def test_a_value_the_fmu_refuses_fails_the_run_there(tmp_path):
    """An FMU given by path: no range is known up front, the FMU refuses the value."""
    events = "[[events]]\nat = 0.3\nset = { \"plant.noise_std\" = -1.0 }"
    path = tmp_path / "events.toml"
    text = LOOP.format(events=events, coupling="feedthrough", multiple=1, plant="plant",
                       controller="controller")
    path.write_text(text.replace('type = "plant"', f'fmu = "{project_fmu(PLANT)}"'))
    results = [simulate(load_scenario(path), loop=loop) for loop in ("python", "compiled")]
    assert _rows(results[0]) == _rows(results[1])
    for r in results:
        assert r.status == "failed" and r.fail_time == 0.3 and len(r) == 30
        assert r.reason == (
            "plant: events[0] at t = 0.3 s: setting noise_std = -1.0 failed with status 3: "
            "BicyclePlant: invalid parameter: noise_std = -1.0 rad is out of range: must be "
            "finite and >= 0 (value kept: 0.0)")
