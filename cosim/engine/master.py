"""Fixed-step co-simulation master: ``simulate(scenario) -> Result``.

Every component is an FMI 2.0 co-simulation FMU run with ``fmpy.fmi2.FMU2Slave``
(:class:`~cosim.engine.instance.Instance`); the values are exchanged in the batches planned
by :func:`~cosim.engine.exchange.plan`, in the order of the scenario's coupling scheme
(:mod:`cosim.engine.coupling`).  Start values are set in initialization mode; every value is
read once after initialization.  The communication points are ``t_k = start + k h``, k = 0
.. n, the last at ``stop``, with one row of the result each.

Failures during the run (an FMU error, e.g. fmi2Discard from doStep, a true ``fallen``
output, a NaN in a recorded value) stop it; every row up to that point is kept and the
Result has ``status = "failed"``, ``reason`` and ``fail_time``.  SIGINT (Ctrl-C) stops the run
at the next communication point and raises :class:`SimulationInterrupted` carrying the partial
Result (``status = "interrupted"``).  A component that fails to initialise (a parameter out of
range) and a failed first read raise :class:`~cosim.engine.model.ScenarioError`.
``Result.loops`` holds the effective loop latencies (:func:`cosim.engine.graph.loop_latencies`).
"""

from __future__ import annotations

import os
import signal
import sys
import threading

from fmpy.fmi1 import FMICallException

from cosim.engine.coupling import SCHEMES, Scheme
from cosim.engine.exchange import Plan, Read, plan
from cosim.engine.graph import loop_latencies
from cosim.engine.instance import Instance
from cosim.engine.model import Experiment, RunFailure, Scenario, ScenarioError
from cosim.engine.recorder import Recorder
from cosim.engine.results import Result, make_data


class SimulationInterrupted(KeyboardInterrupt):
    """Ctrl-C during ``simulate``: ``.result`` holds every row simulated so far."""

    def __init__(self, result: Result):
        super().__init__(result.reason)
        self.result = result


def _forget_imports(dirs: list[str]) -> None:
    """Drop the sys.path entries and modules that pythonfmu added from the FMUs' directories.

    pythonfmu puts an FMU's ``resources`` folder on sys.path and imports its slave module by
    name; left behind, a later instance of a rebuilt FMU (another directory, the same module
    names) would get the stale module.
    """
    roots = tuple({os.path.join(p, "") for d in dirs for p in (d, os.path.realpath(d))})
    if not roots:
        return

    def inside(path: str) -> bool:  # no realpath per module: it costs a syscall per part
        return bool(path) and os.path.join(os.path.normpath(path), "").startswith(roots)

    sys.path[:] = [p for p in sys.path if not inside(p)]
    for name, module in list(sys.modules.items()):
        if inside(getattr(module, "__file__", None) or ""):
            del sys.modules[name]


class _SigintFlag:
    """Turn SIGINT into a flag checked between steps (main thread only)."""

    def __init__(self):
        self.hit = False
        self._old = None

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._handler)
        return self

    def _handler(self, _signum, _frame):
        self.hit = True

    def __exit__(self, *exc):
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)
        return False


def _instantiate(scenario: Scenario, instances: dict[str, Instance]) -> None:
    """Instantiate and initialize every component into ``instances`` (freed by the caller)."""
    exp = scenario.experiment
    for name, comp in scenario.components.items():
        instances[name] = inst = Instance(comp)
        mark = inst.n_messages
        try:
            inst.initialize(exp.start, exp.stop)
        except FMICallException:
            raise ScenarioError(f"{scenario.path}: components.{name}.start: {name} failed "
                                f"to initialize: {inst.last_error(mark)}") from None


def _read_all(scenario: Scenario, instances: dict[str, Instance], exchange: Plan) -> None:
    """Every value of the plan, right after initialization."""
    try:
        for item in exchange.sequence:
            if isinstance(item, Read):
                item.batch.read()
        for reads in exchange.reads_of.values():
            for item in reads:
                item.batch.read()
        for i in instances.values():
            i.fallen()
    except FMICallException as exc:
        raise ScenarioError(f"{scenario.path}: reading the initial values failed: {exc}") \
            from None


def simulate(scenario: Scenario) -> Result:
    """Run ``scenario`` (module docstring) and return the Result."""
    exp = scenario.experiment
    result = Result(
        data=make_data(scenario.outputs.variables, []), scenario=str(scenario.path),
        overrides=scenario.overrides, coupling=exp.coupling, step=exp.step,
        delays={c.label: c.delay for c in scenario.connections},
        loops=loop_latencies(scenario))
    instances: dict[str, Instance] = {}
    recorder: Recorder | None = None
    try:
        _instantiate(scenario, instances)
        exchange = plan(scenario, instances)
        recorder = Recorder(exchange, scenario.outputs.variables)
        _read_all(scenario, instances, exchange)
        scheme = SCHEMES[exp.coupling](scenario, instances, exchange, recorder)
        with _SigintFlag() as sigint:
            _run(scheme, exp, result, sigint)
    finally:
        if recorder is not None and len(recorder):
            result.data = recorder.data()
        for inst in instances.values():
            inst.close()
        _forget_imports([inst.unzipdir for inst in instances.values()])
    if result.status == "interrupted":
        raise SimulationInterrupted(result)
    return result


def _run(scheme: Scheme, exp: Experiment, result: Result, sigint: _SigintFlag) -> None:
    """The stepping loop: every communication point of ``exp`` by ``scheme``; a failure or
    SIGINT ends it and is written into ``result``."""
    h, n, t0 = exp.step, exp.n_steps, exp.start
    point = scheme.point
    try:
        for k in range(n + 1):
            last = k == n
            t = t0 + k * h
            point(k, t, last)
            if sigint.hit and not last:
                result.status = "interrupted"
                result.reason = f"interrupted (SIGINT) at t = {t!r} s"
                result.fail_time = t
                return
    except RunFailure as f:
        result.status, result.reason, result.fail_time = "failed", f.reason, f.time
