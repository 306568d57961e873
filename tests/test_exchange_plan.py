"""The master's call plan (cosim.engine.exchange.plan) for the closed loop, per coupling scheme: one
batched get per component and feedthrough level, one set per receiver, in an order that
respects the declared direct feedthrough."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import probe_loop, toml_connections

from cosim import simulate
from cosim.engine.exchange import Read, Write, _kind, plan
from cosim.engine.instance import Instance
from cosim.engine.model import ScenarioError, Variable
from cosim.engine.recorder import Rows
from cosim.project import SCENARIO_DIR, load_scenario

pytestmark = pytest.mark.usefixtures("project_fmu_cache")

PLANT_READS = ["steer_torque_input", "drive_torque", "theta", "theta_dot", "delta",
               "delta_dot", "phi_r_dot", "x", "y", "psi", "theta_measured",
               "delta_measured", "steer_torque"]


@pytest.fixture
def planned():
    made = []

    def make(coupling):
        sc = load_scenario(SCENARIO_DIR / "modified_straight.toml",
                           {"experiment.coupling": coupling, "experiment.stop": 1.0})
        inst = {name: Instance(comp, sc.experiment.stop_variables(name))
                for name, comp in sc.components.items()}
        made.extend(inst.values())
        for i in inst.values():
            i.initialize(0.0, 1.0)
        return sc, inst, plan(sc, inst)
    yield make
    for i in made:
        i.close()


def _calls(items):
    return [(type(x).__name__, x.component, x.batch.names) for x in items]


def test_feedthrough_reads_the_controller_once_after_its_input(planned):
    _, _, p = planned("feedthrough")
    assert _calls(p.sequence) == [
        ("Read", "plant", PLANT_READS),  # fallen: read by the stop check
        ("Write", "controller", ["theta_measured", "delta_measured"]),
        ("Read", "controller", ["steer_command", "wheel_speed_command", "intercept"]),
        ("Write", "plant", ["steer_command", "wheel_speed_command"]),
    ]
    assert p.rereads == []


def test_jacobi_reads_everything_first_then_rereads_the_feedthrough_output(planned):
    _, _, p = planned("jacobi")
    kinds = [type(x) for x in p.sequence]
    assert kinds == [Read, Read, Write, Write]
    assert _calls(p.rereads) == [("Read", "controller", ["steer_command"])]


def test_gauss_seidel_has_one_read_and_one_write_per_component(planned):
    _, _, p = planned("gauss-seidel")
    assert [len(v) for v in p.reads_of.values()] == [1, 1]
    assert [len(v) for v in p.writes_of.values()] == [1, 1]


def test_rows_hold_the_tables_and_the_columns_map_to_them(planned):
    sc, inst, p = planned("feedthrough")
    for item in p.sequence:
        if isinstance(item, Read):
            item.batch.read()
    for i in inst.values():
        i.stop_rule()
    rows = Rows(p.tables)
    rows.append(0.5)
    table = rows.table()
    assert table.shape == (1, 1 + sum(len(t) for t in p.tables))
    row = dict(zip(sc.outputs.variables, table[0, p.columns]))
    assert table[0, 0] == 0.5
    assert row["plant.theta"] == 0.02 and row["plant.fallen"] == 0.0
    assert row["controller.intercept"] == -0.1 and row["controller.wheel_speed_command"] == 7.0
    assert row["plant.theta_measured"] == pytest.approx(0.02 + 0.03, abs=1e-15)
    assert not rows.nonfinite_now()


def _chain(tmp_path, probe_fmu, coupling="feedthrough", *links):
    """plant -> probe (y = u) -> controller -> plant, and probe.steps -> probe2.ticks (probe2's
    echo = ticks: a feedthrough output fed from probe's lowest level), and ``links``."""
    extra = f"""
[components.probe2]
fmu = "{probe_fmu.as_posix()}"
""" + toml_connections(("probe.steps", "probe2.ticks"), *links)
    path = tmp_path / "chain.toml"
    path.write_text(probe_loop(probe_fmu, {}, coupling=coupling, extra=extra, stop=0.1))
    return load_scenario(path)


def test_feedthrough_levels_follow_the_chain(tmp_path, probe_fmu):
    """Each value reaches its receivers within the point, through two hops (probe, then the
    controller) and from a variable of probe's level 0 while its y is read at level 1."""
    sc = _chain(tmp_path, probe_fmu)
    inst = {name: Instance(comp, sc.experiment.stop_variables(name))
            for name, comp in sc.components.items()}
    try:
        for i in inst.values():
            i.initialize(0.0, 0.1)
        calls = [(type(x).__name__, x.component, x.batch.names) for x in plan(sc, inst).sequence]
    finally:
        for i in inst.values():
            i.close()
    assert [c[:2] for c in calls] == [
        ("Read", "plant"), ("Read", "probe"),  # level 0: probe.steps feeds probe2.ticks
        ("Write", "probe"), ("Write", "probe2"),
        ("Read", "probe"), ("Read", "probe"), ("Read", "probe"),  # level 1 (y, echo)
        ("Read", "probe2"), ("Read", "probe2"), ("Read", "probe2"),
        ("Write", "controller"),
        ("Read", "controller"),  # level 2
        ("Write", "plant"),
    ]
    assert calls[1][2] == ["steps"] and calls[3][2] == ["ticks"]
    assert calls[6][2] == ["y", "echo"] and calls[9][2] == ["u", "y", "echo"]
    res = simulate(sc, loop="python")
    assert res.status == "ok" and len(res) == 11
    np.testing.assert_array_equal(res["controller.theta_measured"], res["plant.theta_measured"])
    np.testing.assert_array_equal(res["plant.steer_command"],
                                  -4.0 * res["controller.theta_measured"])  # c1 theta + c0
    np.testing.assert_array_equal(res["probe2.echo"], res["probe.steps"])
    np.testing.assert_array_equal(res["probe.steps"], np.arange(11))


def test_the_plan_refuses_a_variable_of_an_unexchangeable_type():
    """The loader refuses such a recorded column first; the plan's own check, directly."""
    sc = load_scenario(SCENARIO_DIR / "modified_straight.toml")
    assert _kind(sc, "controller", "steer_command") == "Real"
    assert _kind(sc, "controller", "law") == "Enumeration"
    variables = sc.components["controller"].variables  # the project's FMUs have no String
    variables["label"] = Variable("label", "String", "parameter", "fixed", 99)
    with pytest.raises(ScenarioError) as info:
        _kind(sc, "controller", "label")
    assert str(info.value) == (f"{sc.path}: controller.label is a String variable; the master "
                               "exchanges and records only Real, Integer, Enumeration, "
                               "Boolean variables")


def test_jacobi_rereads_two_feedthrough_outputs_into_their_slots(tmp_path, probe_fmu):
    """probe2's y (from u) and echo (from ticks) are both re-read after the inputs are set,
    in one batch: each lands in its own column."""
    sc = _chain(tmp_path, probe_fmu, "jacobi", ("plant.theta_measured", "probe2.u"))
    res = simulate(sc, loop="python")
    assert res.status == "ok"
    np.testing.assert_array_equal(res["probe2.y"], res["plant.theta_measured"])
    np.testing.assert_array_equal(res["probe2.echo"], res["probe.steps"])
    assert np.ptp(res["probe2.y"]) > 0.0 and np.ptp(res["probe2.echo"]) == 10.0


def test_planning_visits_the_variables_of_a_wide_fmu_a_bounded_number_of_times():
    """20,000 outputs without declared dependencies (each depends on every input): the read
    groups look the inputs up once per component, not once per output (planning linear in
    the outputs, not quadratic)."""
    from pathlib import Path

    from cosim.engine import exchange
    from cosim.engine.model import Component, Connection, Experiment, Outputs, Scenario, Variable

    class Counted(dict):
        scans = 0

        def items(self):
            Counted.scans += 1
            return super().items()

    def component(name: str, outputs: int) -> Component:
        variables = Counted({f"y{i}": Variable(f"y{i}", "Real", "output", "continuous", i)
                             for i in range(outputs)})
        variables.update({f"u{i}": Variable(f"u{i}", "Real", "input", "continuous",
                                            outputs + i) for i in range(2)})
        return Component(name, Path(f"{name}.fmu"), None, {}, 1, name, name, "guid", variables)

    wide, other = component("wide", 20_000), component("other", 2)
    conns = (Connection("wide", "y0", "other", "u0"),
             Connection("other", "y0", "wide", "u0", 0.01, 1))
    reads = [("wide", f"y{i}") for i in range(20_000)] + [("other", "y0")]
    scenario = Scenario(Path("wide.toml"), "wide", "", {"wide": wide, "other": other}, conns,
                        Experiment(0.0, 1.0, 0.01, "feedthrough", ("wide", "other")),
                        Outputs(tuple(f"{c}.{v}" for c, v in reads), None, None), {})
    groups = exchange._read_groups(scenario, reads)
    assert Counted.scans <= 2
    assert groups[("wide", "y0")] == ("Real", 0, 0, 0) and groups[("other", "y0")][2] == 1
    assert {g[2] for cv, g in groups.items() if cv[0] == "wide"} == {0}
