"""Runtime support of the project's pythonfmu 0.7.0 slaves: the values of a variable table, the
exception guard and fast variable access.

Bundled into every Python FMU (as part of its copy of ``fmu_controller.fmi``), so that the FMU
needs nothing from this project at run time.
"""

from __future__ import annotations

import ctypes
import functools
import math
from collections.abc import Callable, Iterable, Mapping
from typing import Any

from pythonfmu import (
    Boolean,
    DefaultExperiment,
    Fmi2Causality,
    Fmi2Initial,
    Fmi2Variability,
    Integer,
    Real,
    String,
)
from pythonfmu.enums import Fmi2Status

from .table import Variable

#: the author and default experiment of every FMU of the project
AUTHOR = "bikefmu contributors"
DEFAULT_EXPERIMENT = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=0.01)

_CLASSES = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}


def register_table(slave, table: Iterable[Variable], getter: Callable[[Variable], Callable],
                   setter: Callable[[Variable], Callable]) -> None:
    """Register every variable of ``table`` with the pythonfmu ``slave``, in table order (so
    that the value references are the table positions); ``getter(v)`` and ``setter(v)`` give
    the accessors of variable ``v``.  Outputs are declared ``initial = exact``: pythonfmu reads
    their start values from the getters when the model description is written.
    """
    for v in table:
        extra = {"initial": Fmi2Initial.exact} if v.causality == "output" else {}
        slave.register_variable(_CLASSES[v.type](
            v.name, causality=Fmi2Causality[v.causality],
            variability=Fmi2Variability[v.variability], description=v.fmi_description,
            getter=getter(v), setter=setter(v), **extra))


_CONVERT = {"Real": float, "Integer": int, "Boolean": bool, "String": str}


class TableValues:
    """The parameter and input values of a slave, with the variables of its table registered.

    Inputs (``inputs``, in table order) may be set at any time; parameters (``parameters``)
    only until :attr:`initialized` (a later set is refused and logged); setting an output is
    refused and logged.  Outputs are read through ``outputs`` ({name: getter}).
    """

    def __init__(self, slave, table: Iterable[Variable], outputs: Mapping[str, Callable]):
        self.slave = slave
        table = tuple(table)
        self.input_names = tuple(v.name for v in table if v.causality == "input")
        self.inputs = [float(v.start) for v in table if v.causality == "input"]
        self.parameters: dict[str, Any] = {v.name: v.start for v in table
                                           if v.causality == "parameter"}
        self.initialized = False
        self._outputs = outputs
        register_table(slave, table, self._getter, self._setter)

    def input(self, name: str) -> float:
        """The value of input ``name``."""
        return self.inputs[self.input_names.index(name)]

    def log_error(self, message: str) -> None:
        """Log ``message`` as an error, prefixed with the model name."""
        self.slave.log(f"{self.slave.modelName}: {message}", Fmi2Status.error)

    def step_refusal(self, t: float, h: float) -> str | None:
        """Why fmi2DoStep(t, h) must be refused now, or None: a call before initialization,
        non-finite t or h, h <= 0, or a non-finite input."""
        if not self.initialized:
            return "doStep called before initialization was completed"
        if not (math.isfinite(t) and math.isfinite(h)) or h <= 0.0:
            return (f"doStep refused: communication step size h = {h!r} at t = {t!r}; "
                    "allowed: finite t and finite h > 0")
        for name, value in zip(self.input_names, self.inputs):
            if not math.isfinite(value):
                return (f"doStep refused at t = {t!r}: input {name} = {value!r} is not "
                        "finite; state unchanged")
        return None

    def state(self) -> dict[str, Any]:
        """The values as JSON-able data (for the FMU state)."""
        return {"inputs": dict(zip(self.input_names, self.inputs)),
                "parameters": dict(self.parameters), "initialized": self.initialized}

    def restore(self, state: Mapping[str, Any]) -> None:
        """Restore a :meth:`state`."""
        self.inputs = [float(state["inputs"][name]) for name in self.input_names]
        self.parameters = dict(state["parameters"])
        self.initialized = bool(state["initialized"])

    def _getter(self, v: Variable) -> Callable:
        name = v.name
        if v.causality == "output":
            return self._outputs[name]
        if v.causality == "input":
            i = self.input_names.index(name)
            return lambda: self.inputs[i]
        convert = _CONVERT[v.type]
        return lambda: convert(self.parameters[name])

    def _setter(self, v: Variable) -> Callable:
        name = v.name
        if v.causality == "input":
            i = self.input_names.index(name)

            def set_input(value):
                self.inputs[i] = float(value)
            return set_input
        if v.causality == "output":
            def refuse(value):
                self.log_error(f"Output {name} cannot be set (value {value!r} ignored).")
            return refuse

        def set_parameter(value):
            if self.initialized:
                self.log_error(f"Parameter {name} is fixed: setting it to {value!r} after "
                               f"initialization is refused (value kept: "
                               f"{self.parameters[name]!r}).")
                return
            self.parameters[name] = value
        return set_parameter


def balance_exception_cleanup(slave) -> None:
    """Take one extra reference to the objects pythonfmu's binary releases on a Python exception.

    When a slave method raises, the pythonfmu 0.7.0 export library turns the exception into
    fmi2Fatal and releases its references to the slave instance, its class and its log queue,
    without forgetting them, so fmi2FreeInstance releases them a second time and corrupts the
    interpreter (a segfault at a later garbage collection).  One extra reference per exception
    balances that; with a library that does not double-release, the cost is a small leak.
    """
    for obj in (slave, type(slave), slave.log_queue):
        ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))


def guarded(method: Callable) -> Callable:
    """Wrap a method called by the FMU library so that an exception does not corrupt Python."""
    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        try:
            return method(self, *args, **kwargs)
        except BaseException:
            balance_exception_cleanup(self)
            raise
    return wrapper


def _accessors(slave, kind: str) -> tuple[dict, dict]:
    """({value reference: getter}, {value reference: setter}) of the slave's ``kind`` variables
    (the pythonfmu class name: Real, Integer, Boolean, String), built at the first call."""
    cache = slave.__dict__.setdefault("_bikefmu_accessors", {})
    if kind not in cache:
        found = [(vr, v) for vr, v in slave.vars.items() if type(v).__name__ == kind]
        cache[kind] = ({vr: v.getter for vr, v in found}, {vr: v.setter for vr, v in found})
    return cache[kind]


def fast_get_real(base: type) -> Callable:
    """``get_real`` of ``base`` (pythonfmu's Fmi2Slave) with the getters looked up once.

    Same values as the base method; a value reference that is not a Real variable falls
    back to it, so the error is the base method's.
    """
    def get_real(self, vrs):
        getters = _accessors(self, "Real")[0]
        try:
            return [float(getters[vr]()) for vr in vrs]
        except KeyError:
            return base.get_real(self, vrs)
    return get_real


def fast_set_real(base: type) -> Callable:
    """``set_real`` of ``base`` with the setters looked up once (fallback as ``fast_get_real``)."""
    def set_real(self, vrs, values):
        setters = _accessors(self, "Real")[1]
        if not all(vr in setters for vr in vrs):
            return base.set_real(self, vrs, values)
        for vr, value in zip(vrs, values):
            setters[vr](value)
        return None
    return set_real


#: the generic Fmi2Slave entry points, which take no part in a slave's own logic
ENTRY_POINTS = ("enter_initialization_mode", "terminate", "get_real", "get_integer",
                "get_boolean", "get_string", "set_real", "set_integer", "set_boolean",
                "set_string")


def guard_entry_points(cls: type) -> type:
    """Class decorator: the generic entry points of a slave class (``ENTRY_POINTS`` that it
    does not define itself) wrapped with ``guarded``; get_real and set_real are the base's
    with the accessors looked up once (``fast_get_real``, ``fast_set_real``); the project's
    ``AUTHOR`` and ``DEFAULT_EXPERIMENT``.

    pythonfmu finds the slave class by its ``class Name(Fmi2Slave):`` line, which a decorator
    leaves as it is.
    """
    base = cls.__bases__[0]
    cls.author, cls.default_experiment = AUTHOR, DEFAULT_EXPERIMENT
    fast = {"get_real": fast_get_real(base), "set_real": fast_set_real(base)}
    for name in ENTRY_POINTS:
        if name not in vars(cls):
            setattr(cls, name, guarded(fast.get(name) or getattr(base, name)))
    return cls
