"""The compiled loop (cosim.engine._loop) against the Python loop, with the real FMUs: the same
rows bit for bit, the same status, reason and failure time.

The matrix: every shipped scenario; every coupling scheme, with and without delays and step
multiples, with the Python FMUs, the native FMUs and a mix; Integer and Boolean variables
exchanged, delayed and recorded (tests/fmus/bikefmu_probe.py); every way a run fails (a fall, a
refused doStep, a failed read, a NaN or inf) and Ctrl-C.  Also ``--loop`` and the loop named
in the metadata, and the fallback to the Python loop.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from conftest import FALLING_BICYCLE, probe_loop, read_sidecar, require_built, toml_connections

from cosim import load_scenario, resolve_scenario, shipped_scenarios, simulate
from cosim.cli import main
from cosim.engine import compiled
from cosim.engine.master import LoopError, SimulationInterrupted

pytestmark = [pytest.mark.usefixtures("project_fmu_cache"), pytest.mark.slow]


@pytest.fixture(autouse=True)
def _compiled_loop_built():
    require_built(compiled._loop, "the compiled loop (cosim.engine._loop)")

#: FMU kinds: (plant type, controller type)
KINDS = {"python": ("plant", "controller"), "native": ("native_plant", "native_controller"),
         "mixed": ("native_plant", "controller")}
COUPLINGS = ("feedthrough", "jacobi", "gauss-seidel")

LOOP = """
description = "closed loop of the bit-identity matrix"

[components.plant]
type = "{plant}"
start = {{ theta0 = 0.02, gyro_drift = 0.03, integrator = "rk4", max_substep = 0.0025, noise_std = 0.001, seed = 7 }}

[components.controller]
type = "{controller}"
step_multiple = {multiple}
start = {{ law = "modified", c1 = -4.0, c0 = -0.1, omega0 = 7.0, eps = 0.01, delta1 = 0.05, delta_star = 0.0 }}

{connections}
[experiment]
stop = 1.0
step = 0.01
coupling = "{coupling}"
"""

CONNECTIONS = [("plant.theta_measured", "controller.theta_measured"),
               ("plant.delta_measured", "controller.delta_measured"),
               ("controller.steer_command", "plant.steer_command"),
               ("controller.wheel_speed_command", "plant.wheel_speed_command")]


def _same(a, b) -> None:
    """Two Results of the same scenario: the same rows (bytes) and the same outcome."""
    assert (a.status, a.reason, a.fail_time, len(a)) == (b.status, b.reason, b.fail_time, len(b))
    assert a.data.dtype == b.data.dtype
    assert a.data.tobytes() == b.data.tobytes()


def _both(scenario):
    """(Python loop's Result, compiled loop's Result) of ``scenario``."""
    a, b = simulate(scenario, loop="python"), simulate(scenario, loop="compiled")
    assert (a.loop, b.loop) == ("python", "compiled")
    return a, b


@pytest.mark.parametrize("name", sorted(shipped_scenarios()))
def test_every_shipped_scenario(name):
    """The first 3 s of each; its events (if any) moved into them, to t = 1.5 s."""
    path = resolve_scenario(name)
    events = {f"events.{i}.at": 1.5 for i in range(len(load_scenario(path).events))}
    scenario = load_scenario(path, {"experiment.stop": 3.0, **events})
    assert len(scenario.events) == len(events)
    a, b = _both(scenario)
    assert a.status == "ok" and len(a) == 301
    _same(a, b)


@pytest.mark.parametrize("variant", ["plain", "delays", "multi-rate", "delays+multi-rate"])
@pytest.mark.parametrize("coupling", COUPLINGS)
@pytest.mark.parametrize("kind", sorted(KINDS))
def test_couplings_delays_multi_rate_and_fmu_kinds(tmp_path, kind, coupling, variant):
    plant, controller = KINDS[kind]
    multiple = 2 if "multi-rate" in variant else 1
    path = tmp_path / "loop.toml"
    path.write_text(LOOP.format(plant=plant, controller=controller, multiple=multiple,
                                coupling=coupling, connections=toml_connections(*CONNECTIONS)))
    overrides = {}
    if "delays" in variant:  # in steps of the receiver
        overrides = {"connections.0.delay": 0.01 * multiple, "connections.1.delay": 0.02 * multiple}
    a, b = _both(load_scenario(path, overrides))
    assert a.status == "ok" and len(a) == 101
    _same(a, b)


#: a second probe, every 3 steps, fed with the first one's Integer and Boolean outputs
COUNTER = """
[components.counter]
fmu = "{fmu}"
step_multiple = 3

[[connections]]
from = "probe.steps"
to = "counter.ticks"
delay = {delay}

[[connections]]
from = "probe.broken"
to = "counter.flag"
delay = {delay}
"""


@pytest.mark.parametrize("delay", [0.0, 0.06])
@pytest.mark.parametrize("coupling", COUPLINGS)
def test_integer_and_boolean_values(tmp_path, probe_fmu, coupling, delay):
    path = tmp_path / "probes.toml"
    path.write_text(probe_loop(probe_fmu, {"fault_time": 0.5, "fault_value": 0.25},
                               coupling=coupling, stop=0.99,
                               extra=COUNTER.format(fmu=probe_fmu.as_posix(), delay=delay),
                               order=("controller", "probe", "counter", "plant")))
    a, b = _both(load_scenario(path))
    assert a.status == "ok"
    assert a["counter.ticks"][-1] > 10 and a["counter.flag"][-1] == 1.0
    assert np.unique(a["counter.echo"]).size > 5
    _same(a, b)


def _probe_loop(tmp_path, probe_fmu, coupling, **start):
    path = tmp_path / f"probe_{coupling}.toml"
    path.write_text(probe_loop(probe_fmu, start, coupling=coupling))
    return load_scenario(path)


@pytest.mark.parametrize("coupling", COUPLINGS)
@pytest.mark.parametrize("fault, pattern", [
    # gauss-seidel: the controller gets the probe's output after the probe's step, one
    # step earlier, and a failed get of it fails the controller's visit
    ({"fault_time": 0.3, "fault": 1}, r"NaN in \S.* at t = 0\.(29|3) s$"),
    ({"fault_time": 0.3, "fault": 2}, r"inf in \S.* at t = 0\.(29|3) s$"),
    ({"error_time": 0.42}, (r"(probe: an FMI call at t = 0\.42|controller: an FMI call at "
                            r"t = 0\.41\d*) s failed with status 4: ")),
    ({"step_error_time": 0.37}, (r"probe: doStep from t = 0\.37 s \(h = 0\.01 s\) failed "
                                 r"with status 2: doStep refused at t = 0\.37$")),
])
def test_failures(tmp_path, probe_fmu, coupling, fault, pattern):
    a, b = _both(_probe_loop(tmp_path, probe_fmu, coupling, **fault))
    assert a.status == "failed" and re.match(pattern, a.reason), a.reason
    _same(a, b)


@pytest.mark.parametrize("coupling", COUPLINGS)
def test_fall(tmp_path, coupling):
    path = tmp_path / "fall.toml"
    path.write_text(FALLING_BICYCLE)
    a, b = _both(load_scenario(path, {"experiment.coupling": coupling}))
    assert a.status == "failed" and "fell" in a.reason
    _same(a, b)


@pytest.mark.parametrize("plant", ["python", "native"])
@pytest.mark.parametrize("coupling", COUPLINGS)
def test_without_stop_rules_the_plant_ends_the_run_by_terminating(plant, coupling):
    """No stop_when: the plant's fallen output is not checked; its refused step (fmi2Discard),
    then fmi2Terminated, end the run at the end of that step with the rows of the stop rule's
    run, in both loops."""
    fall = {"components.controller.start.c1": 0.0, "experiment.stop": 3.0,
            "experiment.coupling": coupling}
    if plant == "native":
        fall.update({"components.plant.type": "native_plant",
                     "components.controller.type": "native_controller"})
    ruled = load_scenario(resolve_scenario("straight"), fall)
    assert ruled.experiment.stop_when  # the shipped scenario's rule: plant.fallen
    r, _ = _both(ruled)
    a, b = _both(load_scenario(resolve_scenario("straight"),
                               {**fall, "experiment.stop_when": []}))
    _same(a, b)
    assert r.reason.startswith("plant fell (fallen = true) in the step from t = 1.01 s: ")
    assert a.status == "failed" and a.reason.startswith(
        "plant terminated the simulation (doStep fmi2Discard, fmi2Terminated) in the step from "
        "t = 1.01 s: ")
    assert "the bicycle fell" in a.reason
    assert a.reason.split(" s: ", 1)[1] == r.reason.split(" s: ", 1)[1]  # the plant's message
    assert (a.fail_time, len(a)) == (r.fail_time, len(r)) == (1.02, 102)
    # gauss-seidel records the point after the steps: the rule's check after the refused step
    # left plant.fallen = 1 in its last row; without it the plant's read before the step has 0
    assert not a["plant.fallen"].any()
    for name in a.data.dtype.names:
        if name != "plant.fallen":
            assert a[name].tobytes() == r[name].tobytes(), name


def test_refused_step_of_the_native_plant():
    from cosim.engine import load_scenario as load_generic
    from cosim.project import COMPONENT_TYPES

    scenario = load_generic(resolve_scenario("modified_straight_native"),
                            {"components.plant.start.max_substep": 1e-9}, COMPONENT_TYPES)
    a, b = _both(scenario)
    assert a.status == "failed" and a.fail_time == 0.0 and "1000000 RK4 substeps" in a.reason
    _same(a, b)


@pytest.mark.fault_injection
def test_ctrl_c_stops_the_compiled_loop_with_the_rows_so_far(sigint_after):
    outputs = {"outputs.variables": ["plant.theta", "plant.delta", "controller.steer_command"]}
    scenario = load_scenario(resolve_scenario("modified_straight_native"),
                             {"experiment.stop": 1e5, **outputs})
    sigint_after(0.3)  # the timer thread runs: the compiled loop yields the GIL
    with pytest.raises(SimulationInterrupted) as stop:
        simulate(scenario, loop="compiled")
    res = stop.value.result
    assert res.status == "interrupted" and res.loop == "compiled"
    n = len(res)
    assert 100 < n < 1e7 + 1 and res["time"][-1] == res.fail_time
    assert res.reason == f"interrupted (SIGINT) at t = {res.fail_time!r} s"
    # the rows so far are those of an uninterrupted run
    ref = simulate(load_scenario(resolve_scenario("modified_straight_native"),
                                 {"experiment.stop": res.fail_time, **outputs}), loop="python")
    assert ref.data.tobytes() == res.data.tobytes()


def test_auto_falls_back_to_the_python_loop_and_says_so(monkeypatch):
    scenario = load_scenario(resolve_scenario("straight"), {"experiment.stop": 0.1})
    assert simulate(scenario).loop == "compiled"
    monkeypatch.setattr(compiled, "_loop", None)  # as built without a C compiler
    res = simulate(scenario)
    assert res.loop == "python (the compiled loop is not built (no C compiler at install))"
    assert res.metadata()["loop"] == res.loop
    with pytest.raises(LoopError, match="not built"):
        simulate(scenario, loop="compiled")


def test_run_loop_option(tmp_path, capsys):
    for loop in ("python", "compiled"):
        out = tmp_path / loop
        assert main(["run", "straight", "--set", "experiment.stop=0.3", "--loop", loop,
                     "--output-dir", str(out)]) == 0
        assert read_sidecar(out / "straight.csv")["loop"] == loop
    body = [(tmp_path / loop / "straight.csv").read_bytes() for loop in ("python", "compiled")]
    assert body[0] == body[1]
    assert main(["run", "straight", "--loop", "fast", "--output-dir", str(tmp_path)]) == 2
    assert "loop 'fast': allowed: auto, python, compiled" in capsys.readouterr().err
