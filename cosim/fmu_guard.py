"""Runtime support of the pythonfmu 0.7.0 slaves (standard library only): the exception guard
and the import of their bundled modules.

Each FMU bundles a copy of this file under its own module name (``bikefmu_controller_guard``,
``bikefmu_plant_guard``) so that the FMU needs nothing from this package at run time.
"""

from __future__ import annotations

import ctypes
import functools
import importlib
from collections.abc import Callable
from types import ModuleType


def bundled_module(bundled: str, source: str) -> ModuleType:
    """The FMU's bundled copy ``bundled`` of a module, else ``source`` (the module itself, when
    the slave runs from the source tree and not from an FMU).

    Only a missing ``bundled`` module (or package) falls back; any other import error is raised.
    """
    try:
        return importlib.import_module(bundled)
    except ModuleNotFoundError as exc:
        if exc.name not in (bundled, bundled.partition(".")[0]):
            raise
        return importlib.import_module(source)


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


#: names of the Fmi2Slave entry points a slave wraps with ``guarded`` via ``guard_entry_points``
ENTRY_POINTS = ("enter_initialization_mode", "terminate", "get_real", "get_integer",
                "get_boolean", "get_string", "set_real", "set_integer", "set_boolean",
                "set_string")


def guard_entry_points(base: type) -> dict[str, Callable]:
    """{name: guarded base method} for the generic entry points (assign them in the class body)."""
    return {name: guarded(getattr(base, name)) for name in ENTRY_POINTS}
