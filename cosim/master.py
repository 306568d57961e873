"""Fixed-step co-simulation master: ``simulate(scenario) -> Result``.

Every component is an FMI 2.0 co-simulation FMU run with ``fmpy.fmi2.FMU2Slave`` (each instance
unzipped into its own temporary directory, created with ``loggingOn`` so that its messages go
to the ``bikefmu.cosim`` logger).  Start values are set in initialization mode.  The
communication points are ``t_k = start + k h``; a component with ``step_multiple = N`` steps
from ``t_k`` to ``t_k + N h`` at every ``k`` that is a multiple of ``N`` and is *idle*
otherwise: its inputs are only sampled at its own steps (zero-order hold) and its outputs, as
seen by the other components and in the result, are held from its last step.

Coupling schemes (``experiment.coupling``):

* ``feedthrough`` (default): at each communication point the values are propagated in the
  topological order of the direct feedthrough declared in ModelStructure/Outputs, so a
  controller whose output depends directly on its input acts on the plant's current output
  (no computational delay).  A feedthrough cycle is rejected when the scenario is loaded.
* ``jacobi``: all outputs are read first (a feedthrough output therefore still reflects the
  inputs of the previous step), then all inputs are set, then all components step.
* ``gauss-seidel``: the components are visited in ``experiment.order``; each one gets the
  freshest outputs of the others (already advanced ones included, and an idle multi-rate
  component's output at the end of its current step) and steps at once.

Delays: each delayed connection has a ring buffer of ``delay / h_receiver`` samples, filled
initially with the source's output right after initialization; it is sampled at the
receiver's steps.

Rows: one per communication point (the last at ``stop``), recorded after the exchange, i.e.
each component's inputs are the values it steps with.  Under Gauss-Seidel each component's
values are taken just before it steps.

Failures during the run (an exception from ``doStep``, e.g. fmi2Discard, a true ``fallen``
output, a NaN in a recorded value) stop the run; every row up to that point is kept and the
Result has ``status = "failed"``, ``reason`` and ``fail_time``.  SIGINT (Ctrl-C) stops the run
at the next communication point and raises :class:`SimulationInterrupted` carrying the partial
Result (``status = "interrupted"``).  A component that fails to initialise (a parameter out of
range) raises :class:`~cosim.scenario.ScenarioError`.

Effective loop latency (``Result.loops``, seconds): for every feedback loop through the
connections, the worst case over the loop's state components c (those whose loop output does
not depend directly on the loop's input into them, e.g. the plant; every component of a loop
of direct outputs) and over c's steps t_k of the age t_k - t_j of the information that
reaches c's inputs at t_k after going once round the loop, where t_j is the time of the
output of c it started from.  A component's own step is not counted (its outputs at t_j count
as of t_j; so a single-rate feedthrough loop without delays has 0).  Going back one connection from a receiver stepping at t_k: the configured delay
(``delay_steps`` of the receiver's steps) gives the exchange at t_k' = t_k - delay; there the
source (step multiple N) gives its output as of

* feedthrough: its last step t_j <= t_k' (zero-order hold of a multi-rate source);
* Jacobi: t_k' - N h if it steps at t_k' and the output depends directly on the loop's input
  into it (read before the new inputs are set), else its last step t_j <= t_k';
* Gauss-Seidel: when it steps at t_k', t_k' if visited before the receiver and t_k' - N h
  after it for a direct output; t_k' + N h before and t_k' after it for a state output; when
  idle, its last step t_j for a direct output and t_j + N h for a state output (it has run
  ahead to the end of its current step).

The walk is exact (integer steps over one hyperperiod of the step multiples).  For example a
plant at h with a controller at 4 h under feedthrough: (4 - 1) h plus the configured delays.
"""

from __future__ import annotations

import collections
import logging
import math
import os
import shutil
import signal
import sys
import tempfile
import threading
import weakref
from ctypes import byref
from typing import Any

from fmpy import extract
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)

from cosim.results import Result, make_data
from cosim.scenario import (
    Component,
    Connection,
    Scenario,
    ScenarioError,
    topological_connections,
)

log = logging.getLogger("bikefmu.cosim")
_INSTANCES: weakref.WeakValueDictionary[str, Any] = weakref.WeakValueDictionary()

_FMI2_FATAL = 4
_LEVELS = {0: logging.DEBUG, 1: logging.WARNING, 2: logging.WARNING, 3: logging.ERROR,
           4: logging.CRITICAL}


class SimulationInterrupted(KeyboardInterrupt):
    """Ctrl-C during ``simulate``: ``.result`` holds every row simulated so far."""

    def __init__(self, result: Result):
        super().__init__(result.reason)
        self.result = result


class _Failure(Exception):
    def __init__(self, reason: str, time: float):
        super().__init__(reason)
        self.reason, self.time = reason, time


class _Instance:
    """One running FMU with a snapshot of the values it exposes."""

    def __init__(self, comp: Component, read_vars: list[str]):
        from fmpy import calloc, free
        from fmpy.logging import addLoggerProxy

        self.comp = comp
        self.name = comp.name
        self.N = comp.step_multiple
        self.messages: collections.deque[tuple[int, int, str]] = collections.deque(maxlen=50)
        self.n_messages = 0
        self.fatal = False
        self.fmu: FMU2Slave | None = None
        self.unzipdir = tempfile.mkdtemp(prefix=f"bikefmu-{comp.name}-")
        extract(str(comp.fmu), unzipdir=self.unzipdir)
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(self._callbacks))
        _INSTANCES[comp.name] = self
        self.fmu = FMU2Slave(guid=comp.guid, unzipDirectory=self.unzipdir,
                             modelIdentifier=comp.model_identifier, instanceName=comp.name)
        self.fmu.instantiate(callbacks=self._callbacks, loggingOn=True)
        self.vars = comp.variables
        self.read_vars = list(dict.fromkeys(read_vars))
        self._by_type: dict[str, tuple[list[str], list[int]]] = {}
        for name in self.read_vars:
            kind = self.vars[name].type
            names, vrs = self._by_type.setdefault(kind, ([], []))
            names.append(name)
            vrs.append(self.vars[name].value_reference)
        self.values: dict[str, float] = {}
        self.has_fallen = ("fallen" in self.vars and self.vars["fallen"].type == "Boolean"
                           and self.vars["fallen"].causality == "output")

    def _log(self, _env, instance_name, status, _category, message):
        # FMPy's native logger proxy keeps one Python callback for all instances, so the
        # message goes to the component named by the FMU's instanceName.
        name = instance_name.decode("utf-8", "replace") if isinstance(instance_name, bytes) else ""
        _INSTANCES.get(name, self)._record(status, message)

    def _record(self, status, message):
        text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
        self.messages.append((self.n_messages, status, " ".join(text.split())))
        self.n_messages += 1
        log.log(_LEVELS.get(status, logging.INFO), "%s: %s", self.name, text)

    def last_error(self, since: int = -1) -> str:
        """The component's own error message logged since message number ``since``.

        Prefers the first message of status warning or worse that is not pythonfmu's generic
        report of a Python exception; falls back to the last message.
        """
        recent = [m for m in self.messages if m[0] >= since] or list(self.messages)[-1:]
        if not recent:
            return "no message"
        own = [t for _, st, t in recent if st >= 1 and not t.startswith("Fatal py exception")]
        return own[0] if own else recent[-1][2]

    def set(self, name: str, value: Any) -> None:
        v = self.vars[name]
        vr = [v.value_reference]
        if v.type == "Real":
            self.fmu.setReal(vr, [float(value)])
        elif v.type in ("Integer", "Enumeration"):
            self.fmu.setInteger(vr, [int(value)])
        elif v.type == "Boolean":
            self.fmu.setBoolean(vr, [bool(value)])
        else:
            self.fmu.setString(vr, [str(value)])

    def get(self, name: str) -> Any:
        v = self.vars[name]
        vr = [v.value_reference]
        if v.type == "Real":
            return self.fmu.getReal(vr)[0]
        if v.type in ("Integer", "Enumeration"):
            return self.fmu.getInteger(vr)[0]
        if v.type == "Boolean":
            return self.fmu.getBoolean(vr)[0]
        return self.fmu.getString(vr)[0]

    def refresh(self) -> None:
        """Snapshot every read variable (live values)."""
        for kind, (names, vrs) in self._by_type.items():
            if kind == "Real":
                vals = self.fmu.getReal(vrs)
            elif kind == "Boolean":
                vals = [float(bool(b)) for b in self.fmu.getBoolean(vrs)]
            else:
                vals = self.fmu.getInteger(vrs)
            self.values.update(zip(names, vals))

    def initialize(self, start: float, stop: float) -> None:
        self.fmu.setupExperiment(startTime=start, stopTime=stop)
        self.fmu.enterInitializationMode()
        for name, value in self.comp.start.items():
            self.set(name, value)
        try:
            self.fmu.exitInitializationMode()
        except FMICallException as exc:
            self.fatal = exc.status == _FMI2_FATAL
            raise

    def fallen(self) -> bool:
        return self.has_fallen and bool(self.fmu.getBoolean([self.vars["fallen"].value_reference])[0])

    def close(self) -> None:
        try:
            if self.fmu is not None:
                if not self.fatal:
                    try:
                        self.fmu.terminate()
                    except FMICallException as exc:  # after a failure terminate may be refused
                        log.debug("%s: terminate: %s", self.name, exc)
                self.fmu.freeInstance()
        finally:
            shutil.rmtree(self.unzipdir, ignore_errors=True)


def _forget_imports(dirs: list[str]) -> None:
    """Drop the sys.path entries and modules that pythonfmu added from the (deleted) unzip dirs.

    pythonfmu puts an FMU's ``resources`` folder on sys.path and imports its slave module by
    name; left behind, a later instance of a rebuilt FMU would get the stale module.
    """
    roots = tuple(os.path.join(os.path.realpath(d), "") for d in dirs)
    if not roots:
        return

    def inside(path) -> bool:
        return bool(path) and os.path.join(os.path.realpath(path), "").startswith(roots)

    sys.path[:] = [p for p in sys.path if not inside(p)]
    for name, module in list(sys.modules.items()):
        if inside(getattr(module, "__file__", None) or ""):
            del sys.modules[name]


def _cycles(scenario: Scenario) -> list[list[Connection]]:
    """Simple cycles of connections (component level), each once (rotations removed)."""
    conns = list(scenario.connections)
    found = []

    def walk(path: list[int], visited: set[str]):
        last = conns[path[-1]]
        for j, c in enumerate(conns):
            if c.src != last.dst or j < path[0]:
                continue
            if c.dst == conns[path[0]].src:
                found.append([conns[i] for i in path] + [c])
            elif c.dst not in visited:
                walk(path + [j], visited | {c.dst})

    for i, c in enumerate(conns):
        if c.src == c.dst:
            found.append([c])
        else:
            walk([i], {c.src, c.dst})
    return found


def loop_latencies(scenario: Scenario) -> dict[str, float]:
    """{"a -> b -> a": worst effective latency (s)} of each feedback loop (module docstring)."""
    exp, comps = scenario.experiment, scenario.components
    loops: dict[str, float] = {}
    for cycle in _cycles(scenario):
        states = [j for j, c in enumerate(cycle)  # outputs not directly fed by the loop
                  if cycle[j - 1].dst_var not in comps[c.src].feedthrough(c.src_var)]
        steps = max(_loop_age(cycle[j:] + cycle[:j], comps, exp)
                    for j in states or range(len(cycle)))
        label = " -> ".join([c.src for c in cycle] + [cycle[0].src])
        loops[label] = max(loops.get(label, 0.0), steps * exp.step)
    return dict(sorted(loops.items()))


def _loop_age(cycle: list[Connection], comps: dict[str, Component], exp) -> int:
    """Worst age (base steps) at cycle[0].src's steps of what comes back round ``cycle``."""
    n = {name: comps[name].step_multiple for name in {c.src for c in cycle}}
    period = math.lcm(*n.values())
    start = period * (2 + sum(c.delay_steps * n[c.dst] + 2 * n[c.src] for c in cycle))
    worst = 0
    for k0 in range(start, start + period, n[cycle[0].src]):
        k = k0
        for j in range(len(cycle) - 1, -1, -1):  # back along the loop
            k = _source_time(cycle[j], cycle[j - 1], k - cycle[j].delay_steps * n[cycle[j].dst],
                             n, comps, exp)
        worst = max(worst, k0 - k)
    return worst


def _source_time(c: Connection, incoming: Connection, k: int, n: dict[str, int],
                 comps: dict[str, Component], exp) -> int:
    """The step index as of which c's source output is that its receiver gets at step k."""
    N = n[c.src]
    last = k - k % N
    direct = incoming.dst_var in comps[c.src].feedthrough(c.src_var)
    if exp.coupling == "jacobi":
        return k - N if k == last and direct else last
    if exp.coupling == "gauss-seidel":
        if k != last:  # idle: its last step (direct) or the end of its current step
            return last if direct else last + N
        before = exp.order.index(c.src) < exp.order.index(c.dst)
        if direct:
            return k if before else k - N
        return k + N if before else k
    return last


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


def simulate(scenario: Scenario) -> Result:
    """Run ``scenario`` (module docstring) and return the Result."""
    exp = scenario.experiment
    h = exp.step
    comps = scenario.components
    columns = list(scenario.outputs.variables)
    read: dict[str, list[str]] = {name: [] for name in comps}
    for col in columns:
        comp, var = col.split(".", 1)
        read[comp].append(var)
    for c in scenario.connections:
        read[c.src].append(c.src_var)

    result = Result(
        data=make_data(columns, []), scenario=str(scenario.path), overrides=scenario.overrides,
        coupling=exp.coupling, step=h, delays={c.label: c.delay for c in scenario.connections},
        loops=loop_latencies(scenario))
    instances: dict[str, _Instance] = {}
    rows: list[tuple] = []
    try:
        for name, comp in comps.items():
            instances[name] = inst = _Instance(comp, read[name])
            mark = inst.n_messages
            try:
                inst.initialize(exp.start, exp.stop)
            except FMICallException:
                raise ScenarioError(f"{scenario.path}: components.{name}.start: {name} failed "
                                    f"to initialize: {inst.last_error(mark)}") from None
        for inst in instances.values():
            inst.refresh()
        with _SigintFlag() as sigint:
            _run(scenario, instances, columns, rows, result, sigint)
    finally:
        result.data = make_data(columns, rows)
        for inst in instances.values():
            inst.close()
        _forget_imports([inst.unzipdir for inst in instances.values()])
    if result.status == "interrupted":
        raise SimulationInterrupted(result)
    return result


def _run(scenario: Scenario, inst: dict[str, _Instance], columns: list[str],
         rows: list[tuple], result: Result, sigint: _SigintFlag) -> None:
    exp = scenario.experiment
    h, n, t0 = exp.step, exp.n_steps, exp.start
    conns = list(scenario.connections)
    delayed = [c for c in conns if c.delay_steps > 0]
    topo = topological_connections(scenario.components, conns)
    into: dict[str, list[Connection]] = collections.defaultdict(list)
    for c in conns:
        into[c.dst].append(c)
    buffers = {id(c): collections.deque([inst[c.src].values[c.src_var]] * c.delay_steps)
               for c in delayed}
    col_src = [(inst[col.split(".", 1)[0]], col.split(".", 1)[1]) for col in columns]

    def active(name: str, k: int) -> bool:
        return k % inst[name].N == 0

    def source(c: Connection, k: int):
        src = inst[c.src]
        return src.get(c.src_var) if active(c.src, k) else src.values[c.src_var]

    def deliver(c: Connection, value) -> None:
        """Set the receiver's input through the connection's delay line."""
        if c.delay_steps:
            buf = buffers[id(c)]
            buf.append(value)
            value = buf.popleft()
        inst[c.dst].set(c.dst_var, value)

    def step(i: _Instance, k: int) -> None:
        t, t_end = t0 + k * h, t0 + (k + i.N) * h
        hc = h * i.N
        mark = i.n_messages
        try:
            i.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=hc)
        except FMICallException as exc:
            i.fatal = exc.status == _FMI2_FATAL
            if i.fallen():
                raise _Failure(f"{i.name} fell (fallen = true) in the step from t = {t!r} s: "
                               f"{i.last_error(mark)}", t_end) from None
            raise _Failure(f"{i.name}: doStep from t = {t!r} s (h = {hc!r} s) failed with "
                           f"status {exc.status}: {i.last_error(mark)}", t) from None
        if i.fallen():
            raise _Failure(f"{i.name} fell (fallen = true) in the step from t = {t!r} s",
                           t_end)

    def exchange(k: int) -> None:
        """Feedthrough or Jacobi exchange at t_k (sets inputs, refreshes snapshots)."""
        if exp.coupling == "jacobi":
            values = [(c, source(c, k)) for c in conns if active(c.dst, k)]
            for c, v in values:
                deliver(c, v)
        else:  # feedthrough: delayed values first, then undelayed in topological order
            for c in delayed:
                if active(c.dst, k):
                    inst[c.dst].set(c.dst_var, buffers[id(c)][0])
            for c in topo:
                if active(c.dst, k):
                    inst[c.dst].set(c.dst_var, source(c, k))
        for name, i in inst.items():
            if active(name, k):
                i.refresh()
        if exp.coupling != "jacobi":
            for c in delayed:
                if active(c.dst, k):
                    buf = buffers[id(c)]
                    buf.append(inst[c.src].values[c.src_var])
                    buf.popleft()

    def record(k: int) -> None:
        t = t0 + k * h
        row = (t, *(i.values[var] for i, var in col_src))
        rows.append(row)
        bad = [col for col, v in zip(columns, row[1:]) if isinstance(v, float) and math.isnan(v)]
        if bad:
            raise _Failure(f"NaN in {', '.join(bad)} at t = {t!r} s", t)

    k = 0
    try:
        for k in range(n + 1):
            last = k == n
            if exp.coupling == "gauss-seidel":
                failure = None
                for name in exp.order:
                    i = inst[name]
                    if not active(name, k):
                        continue
                    for c in into[name]:  # freshest: live, also from an idle source
                        deliver(c, inst[c.src].get(c.src_var))
                    i.refresh()
                    if not last and failure is None:
                        try:
                            step(i, k)
                        except _Failure as f:
                            failure = f
                record(k)
                if failure is not None:
                    raise failure
            else:
                exchange(k)
                record(k)
                if not last:
                    for name, i in inst.items():
                        if active(name, k):
                            step(i, k)
            if sigint.hit and not last:
                result.status = "interrupted"
                result.reason = f"interrupted (SIGINT) at t = {t0 + k * h!r} s"
                result.fail_time = t0 + k * h
                return
    except _Failure as f:
        result.status, result.reason, result.fail_time = "failed", f.reason, f.time
