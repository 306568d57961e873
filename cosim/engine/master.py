"""Fixed-step co-simulation master: ``simulate(scenario) -> Result``.

Every component is an FMI 2.0 co-simulation FMU run with ``fmpy.fmi2.FMU2Slave``
(:class:`~cosim.engine.instance.Instance`); the values are exchanged in the batches planned
by :func:`~cosim.engine.exchange.plan`, in the order of the scenario's coupling scheme
(:mod:`cosim.engine.coupling`).  Start values are set in initialization mode, then every
connected input gets its source's value (:func:`_initial_exchange`); every value is read once
after initialization.  The communication points are ``t_k = start + k h``, k = 0 .. n, the
last at ``stop``, with one row of the result each.  The scenario's events set their values at
the start of their point, before its exchange, in both loops (:mod:`cosim.engine.events`).

Two stepping loops run a scenario, with the same FMI calls in the same order and the same
rows bit for bit: the Python loop (:func:`cosim.engine.coupling.run` on the scheme, the
reference) and the compiled loop (:mod:`cosim.engine.compiled`, the C extension
``cosim.engine._loop``).  ``loop="auto"`` (default) takes the compiled loop where it can run
the scenario, else the Python loop; ``Result.loop`` says which loop ran (and, after a
fallback, why).

Failures during the run (an FMU error, e.g. fmi2Discard from doStep, a component asking to
terminate, a stop rule's output true, a NaN or inf in a recorded value) stop it; every row up
to that point is kept and the Result has ``status = "failed"``, ``reason`` and
``fail_time``.  SIGINT (Ctrl-C), SIGTERM (``kill``, ``timeout``, batch schedulers) and SIGHUP
(a closed terminal) stop the run at the next communication point and raise
:class:`SimulationInterrupted` carrying the partial Result (``status = "interrupted"``, the
signal named in ``reason``) and the signal.  A component that cannot be instantiated (e.g. a
Python FMU whose slave module does not import, or a binary that does not load) or fails to
initialise (a parameter out of range) and a failed first read raise
:class:`~cosim.engine.model.ScenarioError` with the FMU's own last message, and so does a run
whose rows cannot fit (:func:`cosim.engine.storage.data_stride`).  With ``csv=PATH`` the
rows are streamed to PATH as the run goes (:mod:`cosim.engine.storage`), also those of a
failed or interrupted run.  ``Result.loops`` holds the effective loop latencies
(:func:`cosim.engine.graph.loop_latencies`).
"""

from __future__ import annotations

import ctypes
import dataclasses
import functools
import os
import signal
import sys
import threading
from collections.abc import Callable
from pathlib import Path

from fmpy.fmi1 import FMICallException

from cosim.engine import compiled, coupling
from cosim.engine.coupling import SCHEMES
from cosim.engine.exchange import Plan, Read, plan
from cosim.engine.graph import loop_latencies, topological_connections
from cosim.engine.instance import Instance, InstantiationError
from cosim.engine.model import Scenario, ScenarioError
from cosim.engine.recorder import Recorder
from cosim.engine.results import Result, make_data
from cosim.engine.storage import CsvStream, RowStore, data_stride
from fmukit.errors import BikefmuError, BikefmuInterrupt

#: the ``loop`` argument of :func:`simulate`
LOOPS = ("auto", "python", "compiled")
_UNSET = object()


class LoopError(BikefmuError, ValueError):
    """``loop="compiled"`` for a scenario the compiled loop cannot run, or an unknown loop."""


#: the signals that stop a run as Ctrl-C does
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class SimulationInterrupted(BikefmuInterrupt):
    """A STOP_SIGNALS signal during ``simulate``: ``.result`` holds every row simulated so
    far, ``.signal`` is the signal's number."""

    def __init__(self, result: Result, signum: int = signal.SIGINT):
        super().__init__(result.reason)
        self.result, self.signal = result, signum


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
    """Turn the STOP_SIGNALS into a flag checked between steps (main thread only): ``hit``,
    ``raised`` (a ctypes int, 1 once hit) for the compiled loop, and the first signal's
    number ``signum`` and ``name`` ("SIGINT" until one arrives)."""

    def __init__(self):
        self.hit = False
        self.raised = ctypes.c_int(0)
        self.signum, self.name = signal.SIGINT, "SIGINT"
        self._old: dict[int, object] = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self._old = {s: signal.signal(s, self._handler) for s in STOP_SIGNALS}
        return self

    def _handler(self, signum, _frame):
        if not self.hit:
            self.signum, self.name = signum, signal.Signals(signum).name
        self.hit = True
        self.raised.value = 1

    def __exit__(self, *exc):
        for s, old in self._old.items():
            signal.signal(s, old)
        return False


def _instantiate(scenario: Scenario, instances: dict[str, Instance]) -> None:
    """Instantiate every component into ``instances`` (freed by the caller), set its start
    values, pass the connected values (:func:`_initial_exchange`) and leave initialization."""
    exp = scenario.experiment
    for name, comp in scenario.components.items():
        try:
            instances[name] = inst = Instance(comp, exp.stop_variables(name),
                                              asks_terminated=not exp.stop_when)
        except InstantiationError as exc:
            _forget_imports([exc.unzipdir])
            raise ScenarioError(f"{scenario.path}: components.{name}.fmu: {name} failed to "
                                f"instantiate: {exc.message}") from None
        _initializing(scenario, inst, "start", "set its start values",
                      functools.partial(inst.enter_initialization, exp.start, exp.stop))
    _initial_exchange(scenario, instances)
    for name, inst in instances.items():
        _initializing(scenario, inst, "start", "initialize", inst.exit_initialization)


def _initializing(scenario: Scenario, inst: Instance, field: str, what: str, call):
    """``call()`` (its result); a failed FMI call is a ScenarioError naming
    ``components.NAME.field``, that NAME failed to ``what``, and the component's own message."""
    mark = inst.n_messages
    try:
        return call()
    except FMICallException:
        raise ScenarioError(f"{scenario.path}: components.{inst.name}.{field}: {inst.name} "
                            f"failed to {what}: {inst.last_error(mark)}") from None


def _initial_exchange(scenario: Scenario, instances: dict[str, Instance]) -> None:
    """In initialization mode, set every connected input to its source's value.

    The connections are visited in the order of direct feedthrough (a delay does not matter
    here: a delay line starts from its source's initial value), in passes until no input
    changes, at most one pass per component (a loop of direct feedthrough need not settle).
    So the first communication point starts from the same values under every coupling.
    """
    undelayed = [dataclasses.replace(c, delay_steps=0) for c in scenario.connections]
    given: dict[tuple[str, str], object] = {}
    for _ in scenario.components:
        changed = False
        for c in topological_connections(scenario.components, undelayed):
            src, dst = instances[c.src], instances[c.dst]
            value = _initializing(scenario, src, "fmu", f"give {c.src_var} in initialization "
                                  "mode", functools.partial(src.get, c.src_var))
            if given.get((c.dst, c.dst_var), _UNSET) != value:
                _initializing(scenario, dst, "fmu", f"take {c.dst_var} in initialization mode",
                              functools.partial(dst.set, c.dst_var, value))
                given[(c.dst, c.dst_var)] = value
                changed = True
        if not changed:
            return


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
            i.stop_rule()
    except FMICallException as exc:
        raise ScenarioError(f"{scenario.path}: reading the initial values failed: {exc}") \
            from None


def _loop_of(scenario: Scenario, loop: str) -> tuple[bool, str]:
    """(whether the compiled loop runs ``scenario``, the Result's ``loop`` text) for the
    ``loop`` argument; LoopError if it cannot be honoured."""
    if loop not in LOOPS:
        raise LoopError(f"loop {loop!r}: allowed: {', '.join(LOOPS)}")
    why = compiled.unavailable(scenario)
    if loop == "compiled" and why is not None:
        raise LoopError(f"loop 'compiled': {why}")
    if loop == "python":
        return False, "python"
    return (True, "compiled") if why is None else (False, f"python ({why})")


def _column_types_and_units(scenario: Scenario) -> dict[str, dict[str, str]]:
    """``types`` and ``units`` of the Result of ``scenario``: each recorded column's FMI type
    and unit (only the columns that have one), from the FMUs' model descriptions."""
    types, units = {}, {}
    for column in scenario.outputs.variables:
        comp, var = column.split(".", 1)
        variable = scenario.components[comp].variables[var]
        types[column] = variable.type
        if variable.unit is not None:
            units[column] = variable.unit
    return {"types": types, "units": units}


def simulate(scenario: Scenario, *, loop: str = "auto", csv: str | Path | None = None,
             progress: Callable[[int], None] | None = None) -> Result:
    """Run ``scenario`` (module docstring) and return the Result.

    ``loop``: one of LOOPS (module docstring).  ``csv``: the CSV file the rows are streamed
    to (:mod:`cosim.engine.storage`; WriteError if it cannot be written).  ``progress``:
    called with the number of new rows after each chunk of rows is stored (at most
    :data:`~cosim.engine.storage.CHUNK_ROWS`; the rows of a run add up to ``n_steps + 1``
    unless it stops early), e.g. a progress bar's ``update``.
    """
    exp = scenario.experiment
    use_compiled, loop_text = _loop_of(scenario, loop)
    stride = data_stride(scenario, csv)
    result = Result(
        data=make_data(scenario.outputs.variables, []), scenario=str(scenario.path),
        overrides=scenario.overrides, coupling=exp.coupling, step=exp.step,
        delays={c.label: c.delay for c in scenario.connections},
        loops=loop_latencies(scenario), loop=loop_text,
        events=[str(e) for e in scenario.events], **_column_types_and_units(scenario))
    instances: dict[str, Instance] = {}
    store: RowStore | None = None
    stream: CsvStream | None = None
    try:
        _instantiate(scenario, instances)
        exchange = plan(scenario, instances)
        _read_all(scenario, instances, exchange)
        stream = None if csv is None else CsvStream(csv, result)
        store = RowStore(scenario.outputs.variables, exp.n_steps + 1, stride, stream, progress)
        recorder = Recorder(exchange, scenario.outputs.variables, store)
        scheme = SCHEMES[exp.coupling](scenario, instances, exchange, recorder)
        with _SigintFlag() as sigint:
            if use_compiled:
                compiled.run(scheme, exp, result, sigint, store)
            else:
                coupling.run(scheme, exp, result, sigint)
        recorder.flush()
    except BaseException:
        if stream is not None:
            stream.discard()
        raise
    finally:
        if store is not None:
            result.data, result.rows, result.stride = store.data(), store.rows, store.stride
        for inst in instances.values():
            inst.close()
        _forget_imports([inst.unzipdir for inst in instances.values()])
    if stream is not None:
        stream.finish(result)
    if result.status == "interrupted":
        raise SimulationInterrupted(result, sigint.signum)
    return result
