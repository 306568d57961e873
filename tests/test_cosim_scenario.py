"""Scenario loading and validation (real FMUs' modelDescription.xml; no simulation)."""

from __future__ import annotations

import math
import shutil

import pytest
from conftest import CLOSED_LOOP_CONNECTIONS

from cosim import ScenarioError, load_scenario, project_fmu
from cosim.engine.model import StopRule

BASE = """
description = "test loop"

[components.plant]
type = "plant"
start = { theta0 = 0.02, gyro_drift = 0.03 }

[components.controller]
type = "controller"
start = { law = "linear", c1 = -4.0, c0 = 0.0, omega0 = 7.0 }

""" + CLOSED_LOOP_CONNECTIONS + """
[experiment]
stop = 1.0
step = 0.01
"""


pytestmark = pytest.mark.usefixtures("project_fmu_cache")


@pytest.fixture
def base(tmp_path):
    path = tmp_path / "loop.toml"
    path.write_text(BASE)
    return path


def test_valid_scenario_and_overrides(base):
    s = load_scenario(base, {"experiment.step": 0.02, "components.controller.start.c1": -3,
                             "connections.0.delay_steps": 2})
    assert s.experiment.step == 0.02 and s.experiment.n_steps == 50
    assert s.components["controller"].start["c1"] == -3
    assert s.components["plant"].fmu == project_fmu("BicyclePlant")
    c = s.connections[0]
    assert (c.src, c.src_var, c.dst, c.dst_var) == ("plant", "theta_measured", "controller",
                                                   "theta_measured")
    assert c.delay_steps == 2 and c.delay == pytest.approx(0.04)
    assert s.experiment.coupling == "feedthrough"
    assert "controller.intercept" in s.outputs.variables
    assert s.components["controller"].feedthrough("steer_command") == ("theta_measured",)
    assert s.components["plant"].feedthrough("theta") == ()
    assert s.overrides["experiment.step"] == 0.02
    assert s.experiment.stop_when == ()


def test_an_enumeration_is_given_by_name_or_value(base):
    """law and mode are Enumerations: a scenario names the item (or gives its value); the
    scenario holds the name, the FMU gets the value."""
    by_value = load_scenario(base, {"components.controller.start.law": 1,
                                    "components.plant.start.mode": "torque"})
    controller = by_value.components["controller"]
    assert controller.start["law"] == "linear"
    assert by_value.components["plant"].start["mode"] == "torque"
    law = controller.variables["law"]  # its start value in the FMU: the main job's law
    assert (law.type, law.start, law.fmi_value("modified"), law.fmi_value("linear")) == (
        "Enumeration", "modified", 2, 1)
    assert [(item.name, item.value) for item in law.items] == [("linear", 1), ("modified", 2)]


def test_stop_rules_are_boolean_outputs_by_component(base):
    s = load_scenario(base, {"experiment.stop_when": ["plant.fallen"]})
    assert s.experiment.stop_when == (StopRule("plant", "fallen"),)
    assert s.experiment.stop_variables("plant") == ("fallen",)
    assert s.experiment.stop_variables("controller") == ()


CASES = [
    ("unknown component", {"connections.0.to": "controler.theta_measured"},
     ["connections[0].to", "unknown component 'controler'", "'controller'"]),
    ("unknown variable", {"connections.0.from": "plant.theta_measurd"},
     ["connections[0].from", "no variable 'theta_measurd'", "'theta_measured'"]),
    ("output to output", {"connections.0.to": "controller.intercept"},
     ["connections[0].to", "is an output", "'to' must be an input"]),
    ("input to input", {"connections.0.from": "plant.drive_torque"},
     ["connections[0].from", "is an input", "'from' must be an output"]),
    ("two connections into one input", {"connections.1.to": "plant.wheel_speed_command"},
     ["connections[2].to", "already fed by connections[1]"]),
    ("type mismatch", {"connections.0.from": "plant.fallen"},
     ["connections[0]", "type mismatch", "Boolean", "Real"]),
    ("start of an output", {"components.controller.start.intercept": 1.0},
     ["components.controller.start.intercept", "is an output", "parameters and inputs"]),
    ("start of wrong type", {"components.controller.start.c1": "-4"},
     ["components.controller.start.c1", "wrong type", "Real"]),
    ("enumeration name misspelt", {"components.controller.start.law": "modifed"},
     ["components.controller.start.law", "'modifed' is not allowed",
      "(did you mean 'modified'?)", "allowed: 'linear', 'modified' (or their values 1, 2)"]),
    ("enumeration value of no item", {"components.controller.start.law": 3},
     ["components.controller.start.law", "3 is not allowed",
      "allowed: 'linear', 'modified' (or their values 1, 2)"]),
    ("enumeration of the wrong type", {"components.plant.start.mode": True},
     ["components.plant.start.mode", "True is not allowed", "'servo', 'torque'"]),
    ("unknown parameter", {"components.controller.start.c11": 1.0},
     ["components.controller.start.c11", "no variable 'c11'", "'c1'"]),
    ("negative delay", {"connections.0.delay": -0.01},
     ["connections[0].delay", "negative"]),
    ("delay not a multiple", {"connections.0.delay": 0.015},
     ["connections[0].delay", "not a multiple", "nearest valid values: 0.01 or 0.02"]),
    ("delay not a multiple of a slow receiver",
     {"connections.0.delay": 0.03, "components.controller.step_multiple": 2},
     ["connections[0].delay", "0.02", "nearest valid values: 0.02 or 0.04"]),
    ("both delay forms", {"connections.0.delay": 0.01, "connections.0.delay_steps": 1},
     ["connections[0]", "not both"]),
    ("zero step", {"experiment.step": 0.0}, ["experiment.step", "allowed: a step > 0"]),
    ("negative step", {"experiment.step": -0.01}, ["experiment.step", "allowed: a step > 0"]),
    ("stop before start", {"experiment.start": 2.0}, ["experiment.stop", "stop > start"]),
    ("stop not on the grid", {"experiment.stop": 1.005},
     ["experiment.stop", "not a multiple", "nearest valid stop times"]),
    ("unknown coupling", {"experiment.coupling": "jacoby"},
     ["experiment.coupling", "'jacobi'", "'gauss-seidel'"]),
    ("bad gauss-seidel order", {"experiment.coupling": "gauss-seidel",
                                "experiment.order": ["plant"]},
     ["experiment.order", "every component exactly once"]),
    ("stop rule of an unknown variable", {"experiment.stop_when": ["plant.falen"]},
     ["experiment.stop_when[0]", "no variable 'falen'", "'fallen'"]),
    ("stop rule of an unknown component", {"experiment.stop_when": ["plant.fallen", "bike.x"]},
     ["experiment.stop_when[1]", "unknown component 'bike'", "plant, controller"]),
    ("stop rule of a Real output", {"experiment.stop_when": ["plant.theta"]},
     ["experiment.stop_when[0]", "plant.theta is a Real output",
      "a Boolean output of plant (fallen)"]),
    ("stop rule of an input", {"experiment.stop_when": ["controller.theta_measured"]},
     ["experiment.stop_when[0]", "is a Real input", "a Boolean output of controller (none)"]),
    ("stop rule twice", {"experiment.stop_when": ["plant.fallen", "plant.fallen"]},
     ["experiment.stop_when[1]", "listed already"]),
    ("stop rules not a list", {"experiment.stop_when": "plant.fallen"},
     ["experiment.stop_when", "a list of 'component.variable' Boolean outputs"]),
    ("unknown key", {"experiment.stpo": 3.0}, ["experiment.stpo", "unknown key", "'stop'"]),
    ("unknown type", {"components.plant.type": "bike"},
     ["components.plant.type", "'plant'", "'controller'"]),
    ("missing fmu", {"components.plant.fmu": "nowhere/BicyclePlant.fmu"},
     ["components.plant.fmu", "does not exist"]),
    ("bad step multiple", {"components.plant.step_multiple": 0},
     ["components.plant.step_multiple", "integer >= 1"]),
    ("unknown output column", {"outputs.variables": ["plant.theta", "plant.lean"]},
     ["outputs.variables[1]", "no variable 'lean'"]),
    ("feedthrough loop", {"connections.0.from": "controller.steer_command"},
     ["connections", "algebraic loop",
      "controller.steer_command -> controller.theta_measured"]),
]


@pytest.mark.parametrize("overrides, texts", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_validation_error(base, overrides, texts):
    with pytest.raises(ScenarioError) as info:
        load_scenario(base, overrides)
    message = str(info.value)
    assert message.startswith(str(base)), message
    for text in texts:
        assert text in message, message
    assert "\n" not in message


def test_feedthrough_loop_allowed_with_delay_or_jacobi(base):
    loop = {"connections.0.from": "controller.steer_command"}
    load_scenario(base, {**loop, "connections.0.delay_steps": 1})
    load_scenario(base, {**loop, "experiment.coupling": "jacobi"})


def test_corrupt_fmu(base, tmp_path):
    (tmp_path / "broken.fmu").write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(ScenarioError, match=r"components\.plant\.fmu: .*not a valid FMU"):
        load_scenario(base, {"components.plant.fmu": "broken.fmu"})


def test_fmu_path_relative_to_scenario(base, tmp_path):
    shutil.copy(project_fmu("SteeringController"), tmp_path / "ctl.fmu")
    s = load_scenario(base, {"components.controller.fmu": "ctl.fmu"})
    assert s.components["controller"].fmu == (tmp_path / "ctl.fmu").resolve()


def test_unreadable_scenarios(tmp_path):
    with pytest.raises(ScenarioError, match="does not exist"):
        load_scenario(tmp_path / "none.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[experiment\nstop = 1")
    with pytest.raises(ScenarioError, match="invalid TOML"):
        load_scenario(bad)


@pytest.mark.slow
def test_shipped_scenarios_are_valid():
    from cosim import shipped_scenarios
    shipped = shipped_scenarios()
    assert len(shipped) == 10
    for name, (path, description) in shipped.items():
        s = load_scenario(path)
        assert description and s.experiment.step == 0.01, name
        assert s.components["controller"].start["c1"] == -4.0


def test_the_generic_loader_takes_the_component_types_it_is_given(base):
    from cosim.engine import load_scenario as load_generic

    with pytest.raises(ScenarioError, match=r"components\.plant\.type: 'plant' is not allowed; "
                                            r"allowed: none \(give 'fmu', a path\)"):
        load_generic(base)
    called = []

    def fmu_of(name):
        def build():
            called.append(name)
            return project_fmu(name)
        return build

    def unused():
        raise AssertionError("a type the scenario does not use is resolved")

    types = {"plant": fmu_of("BicyclePlant"), "controller": fmu_of("SteeringController"),
             "unused": unused}
    s = load_generic(base, {"experiment.step": 0.02}, types)
    assert called == ["BicyclePlant", "SteeringController"]
    assert s.components["plant"].fmu == project_fmu("BicyclePlant")
    assert s.components["plant"].type == "plant" and s.experiment.n_steps == 50
    with pytest.raises(ScenarioError, match="'unused'"):
        load_generic(base, {"components.plant.type": "plnt"}, types)


def test_a_scenario_file_that_is_not_utf8_is_named(tmp_path):
    path = tmp_path / "latin1.toml"
    path.write_bytes(b'description = "caf\xe9"\n')
    with pytest.raises(ScenarioError, match=r"latin1\.toml: not UTF-8 text \(byte 18"):
        load_scenario(path)


def test_infinite_real_start_values_reach_the_fmu_nan_is_refused(base):
    s = load_scenario(base, {"components.plant.start.steer_rate_limit": math.inf})
    assert s.components["plant"].start["steer_rate_limit"] == math.inf
    with pytest.raises(ScenarioError, match=r"components\.plant\.start\.theta0: nan is not "
                                            r"allowed: theta0 needs a number"):
        load_scenario(base, {"components.plant.start.theta0": math.nan})


@pytest.mark.parametrize("seed", [10_000_000_000, 2**31, -2**31 - 1])
def test_integer_start_values_outside_an_fmi_integer_are_refused(base, seed):
    with pytest.raises(ScenarioError, match=rf"components\.plant\.start\.seed: {seed} is out of "
                                            r"range: an FMI Integer is in \[-2147483648, "
                                            r"2147483647\]"):
        load_scenario(base, {"components.plant.start.seed": seed})


@pytest.mark.parametrize("overrides, fragment", [
    ({"experiment.step": 5e-324}, "experiment.step: 5e-324 s gives inf communication steps"),
    ({"experiment.step": 1e-12}, "at most 1e+09"),
    ({"outputs.variables": ["plant.theta", "controller.intercept", "plant.theta"]},
     "outputs.variables[2]: plant.theta is listed already (outputs.variables[0])"),
    ({"outputs.plot": "run.jpg"}, "outputs.plot: 'run.jpg' is not allowed: a .png file"),
    ({"outputs.csv": "run.txt"}, "outputs.csv: 'run.txt' is not allowed: a .csv file"),
    ({"outputs.csv": "../../elsewhere.csv"}, "relative to the output directory, without '..'"),
    ({"outputs.plot": "/tmp/elsewhere.png"}, "relative to the output directory, without '..'"),
])
def test_experiment_and_output_values_are_checked_up_front(base, overrides, fragment):
    with pytest.raises(ScenarioError) as info:
        load_scenario(base, overrides)
    assert fragment in str(info.value)


def test_an_fmu_path_that_is_a_directory_is_named(tmp_path):
    folder = tmp_path / "unpacked.fmu"
    folder.mkdir()
    path = tmp_path / "dir.toml"
    path.write_text(f'[components.a]\nfmu = "{folder.as_posix()}"\n[experiment]\nstop = 1.0\n')
    with pytest.raises(ScenarioError, match="is a directory; allowed: an FMU file"):
        load_scenario(path)


def test_scenario_text_with_an_fmu_resolver(base, tmp_path):
    """The text loader with a resolver: every component's FMU (type or fmu) is the resolver's,
    given the table after the overrides and its checks; without one, as load_scenario."""
    from cosim import load_scenario_text

    local = tmp_path / "local"
    local.mkdir()
    for name in ("BicyclePlant", "SteeringController"):
        shutil.copy(project_fmu(name), local / f"{name}.fmu")
    seen = []

    def resolver(name, table):
        seen.append((name, dict(table)))
        model = "BicyclePlant" if name == "plant" else "SteeringController"
        return local / f"{model}.fmu"

    text = BASE.replace('type = "controller"', 'fmu = "elsewhere/ctl.fmu"')
    s = load_scenario_text(text, tmp_path / "remote" / "loop.toml",
                           {"components.plant.start.theta0": 0.05}, resolver)
    assert s.components["plant"].fmu == local / "BicyclePlant.fmu"
    assert s.components["controller"].fmu == local / "SteeringController.fmu"
    assert s.name == "loop" and s.path == (tmp_path / "remote" / "loop.toml").resolve()
    assert seen == [("plant", {"type": "plant", "start": {"theta0": 0.05, "gyro_drift": 0.03}}),
                    ("controller", {"fmu": "elsewhere/ctl.fmu", "start": {
                        "law": "linear", "c1": -4.0, "c0": 0.0, "omega0": 7.0}})]
    assert load_scenario_text(BASE, base).components == load_scenario(base).components
    with pytest.raises(ScenarioError, match=r"components\.plant\.type: 'plnt' is not allowed"):
        load_scenario_text(BASE, base, {"components.plant.type": "plnt"}, resolver)
    with pytest.raises(ScenarioError, match=r"loop\.toml: invalid TOML"):
        load_scenario_text("[experiment\nstop = 1", base, fmu_resolver=resolver)
    with pytest.raises(ScenarioError, match=r"components\.plant\.fmu: FMU file .* does not "
                                            r"exist"):
        load_scenario_text(BASE, base, {"components.plant.fmu": "x.fmu"},
                           lambda name, table: tmp_path / "missing.fmu")
