"""The connection graph of the generic master (cosim.engine.graph) on components declared by
hand: feedthrough loops, the feedthrough order of the connections, feedback cycles."""

from __future__ import annotations

from pathlib import Path

from cosim.engine.graph import cycles, feedthrough_loop, topological_connections
from cosim.engine.model import Component, Connection, Variable


def component(name: str, inputs: tuple[str, ...], outputs: dict[str, tuple[str, ...]]):
    """A component whose ``outputs`` depend directly on the given inputs."""
    variables = {v: Variable(v, "Real", "input", "continuous", i)
                 for i, v in enumerate(inputs)}
    variables.update({v: Variable(v, "Real", "output", "continuous", 100 + i, deps)
                      for i, (v, deps) in enumerate(outputs.items())})
    return Component(name, Path(f"{name}.fmu"), None, {}, 1, name, name, "", variables)


#: a plant (state output x, input u), a controller whose command c follows its input e
#: directly (not its input d) and a sensor whose output m follows its input i directly
COMPONENTS = {
    "plant": component("plant", ("u",), {"x": ()}),
    "controller": component("controller", ("e", "d"), {"c": ("e",)}),
    "sensor": component("sensor", ("i",), {"m": ("i",)}),
}


def test_feedthrough_order_sets_each_input_before_the_outputs_that_depend_on_it():
    to_plant = Connection("controller", "c", "plant", "u")
    to_controller = Connection("sensor", "m", "controller", "e")
    to_sensor = Connection("plant", "x", "sensor", "i")
    order = topological_connections(COMPONENTS, [to_plant, to_controller, to_sensor])
    assert order == [to_sensor, to_controller, to_plant]
    assert feedthrough_loop(COMPONENTS, order) is None
    delayed = Connection("controller", "c", "plant", "u", 0.01, 1)
    assert topological_connections(COMPONENTS, [delayed, to_sensor]) == [to_sensor]


def test_a_loop_of_direct_outputs_is_found_and_broken_by_a_delay():
    a = Connection("controller", "c", "sensor", "i")
    b = Connection("sensor", "m", "controller", "e")
    loop = feedthrough_loop(COMPONENTS, [a, b])
    assert loop is not None and set(map(id, loop)) == {id(a), id(b)}
    assert feedthrough_loop(COMPONENTS, [a, Connection("sensor", "m", "controller", "e",
                                                        0.01, 1)]) is None
    through_plant = [Connection("controller", "c", "plant", "u"),
                     Connection("plant", "x", "controller", "e")]
    assert feedthrough_loop(COMPONENTS, through_plant) is None  # the plant's x is a state


def test_cycles_are_listed_once():
    links = [Connection("plant", "x", "sensor", "i"),
             Connection("sensor", "m", "controller", "e"),
             Connection("controller", "c", "plant", "u"),
             Connection("plant", "x", "controller", "d")]
    found = [[(c.src, c.dst) for c in cycle] for cycle in cycles(links)]
    assert found == [[("plant", "sensor"), ("sensor", "controller"), ("controller", "plant")],
                     [("controller", "plant"), ("plant", "controller")]]
