"""Runtime support of the project's pythonfmu 0.7.0 slaves: registration from a variable table,
the exception guard and fast variable access.

Bundled into every Python FMU (as part of its copy of ``fmu_controller.fmi``), so that the FMU
needs nothing from this project at run time.
"""

from __future__ import annotations

import ctypes
import functools
from collections.abc import Callable, Iterable

from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Variability, Integer, Real, String

from .table import Variable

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
    with the accessors looked up once (``fast_get_real``, ``fast_set_real``).

    pythonfmu finds the slave class by its ``class Name(Fmi2Slave):`` line, which a decorator
    leaves as it is.
    """
    base = cls.__bases__[0]
    fast = {"get_real": fast_get_real(base), "set_real": fast_set_real(base)}
    for name in ENTRY_POINTS:
        if name not in vars(cls):
            setattr(cls, name, guarded(fast.get(name) or getattr(base, name)))
    return cls
