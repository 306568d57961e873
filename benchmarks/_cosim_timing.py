"""The master timed: its stepping loops wrapped with a timer, runs of a scenario, the planned
instances that the bare loops step (bench_cosim.py)."""

from __future__ import annotations

import contextlib
import time

from _common import ROOT

from cosim import load_scenario
from cosim.engine import compiled, coupling, master
from cosim.engine.exchange import plan
from cosim.engine.instance import Instance

SCENARIO = str(ROOT / "scenarios" / "modified_straight.toml")
NATIVE = str(ROOT / "scenarios" / "modified_straight_native.toml")


class _LoopTimer:
    """Wraps a stepping loop function (``module.name``) and keeps the wall time of its last
    call."""

    def __init__(self, module, name: str):
        self.inner = getattr(module, name)
        self.last = float("nan")
        setattr(module, name, self)

    def __call__(self, *args, **kwargs):
        t0 = time.perf_counter()
        try:
            return self.inner(*args, **kwargs)
        finally:
            self.last = time.perf_counter() - t0


LOOPS = {"python": _LoopTimer(coupling, "run"), "compiled": _LoopTimer(compiled, "run")}


def run_master(scenario, loop: str = "python") -> tuple[float, float]:
    """(loop wall s, whole simulate wall s) of one run with ``loop``."""
    t0 = time.perf_counter()
    result = master.simulate(scenario, loop=loop)
    whole = time.perf_counter() - t0
    if result.status != "ok":
        print(f"  warning: master run {result.status}: {result.reason}")
    return LOOPS[loop].last, whole


def run_bikefmu(path: str, overrides: dict, loop: str) -> tuple[float, float]:
    """(loop wall s, wall s of load_scenario + simulate) of one run."""
    t0 = time.perf_counter()
    sc = load_scenario(path, overrides)
    result = master.simulate(sc, loop=loop)
    wall = time.perf_counter() - t0
    if result.status != "ok":
        raise RuntimeError(f"{path}: {result.reason}")
    return LOOPS[loop].last, wall


def scenario_for(h: float, stop: float, integrator: str = "rk4", **extra):
    """The scenario with step h (s), stop (s) and the plant's integrator."""
    return load_scenario(SCENARIO, {"experiment.step": h, "experiment.stop": stop,
                                    "components.plant.start.integrator": integrator, **extra})


def all_outputs(h: float, stop: float, integrator: str = "rk4"):
    """:func:`scenario_for` recording every input and output."""
    sc = scenario_for(h, stop, integrator)
    names = [f"{c}.{v}" for c, comp in sc.components.items()
             for v, var in comp.variables.items() if var.causality in ("input", "output")]
    return scenario_for(h, stop, integrator, **{"outputs.variables": names})


@contextlib.contextmanager
def planned(scenario):
    """(instances, plan) of ``scenario``, initialised as the master does; freed afterwards."""
    exp = scenario.experiment
    inst = {name: Instance(comp) for name, comp in scenario.components.items()}
    try:
        for i in inst.values():
            i.initialize(exp.start, exp.stop)
        yield inst, plan(scenario, inst)
    finally:
        for i in inst.values():
            i.close()
        master._forget_imports([i.unzipdir for i in inst.values()])
