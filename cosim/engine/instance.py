"""One running FMU of a co-simulation: FMPy's ``FMU2Slave`` with batched FMI calls.

:class:`Instance` instantiates an FMU from the files of :func:`cosim.engine.unpack.unpacked`
(extracted once per archive content and reused) with ``loggingOn`` (its messages go to this
module's logger, ``cosim.engine.instance``, and are kept for error reports) and sets the start
values in initialization mode.

:class:`Batch` is the master's hot path: one ``fmi2GetReal``/``fmi2SetReal`` (or Integer,
Boolean) of a fixed list of variables through value-reference and value arrays allocated
once.  It calls the FMU's function directly, with arguments that are already ctypes
objects and no ``argtypes`` (:meth:`Instance.function`), where FMPy's ``getReal`` builds
both arrays and a list and converts every argument on each call.  The value array may be a
view into a larger array (:func:`view`), so that a batch reads straight into the master's
table of current values.  A status worse than fmi2Warning raises FMPy's
``FMICallException``, as FMPy's own wrappers do.  :meth:`Batch.call` describes the same
call by addresses (:class:`Call`) for the compiled loop (:mod:`cosim.engine.compiled`).
"""

from __future__ import annotations

import collections
import ctypes
import logging
import weakref
from ctypes import byref
from dataclasses import dataclass
from typing import Any

from fmpy import calloc, free
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2Boolean,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2Discard,
    fmi2Error,
    fmi2Fatal,
    fmi2Integer,
    fmi2OK,
    fmi2Real,
    fmi2Terminated,
    fmi2ValueReference,
    fmi2Warning,
)
from fmpy.logging import addLoggerProxy

from cosim.engine.model import Component
from cosim.engine.unpack import unpacked
from fmukit.errors import BikefmuError

log = logging.getLogger(__name__)

#: instanceName -> Instance, for routing log messages (FMPy keeps one logger callback)
_INSTANCES: weakref.WeakValueDictionary[str, Instance] = weakref.WeakValueDictionary()

_TRUE = ctypes.c_int(1)
#: FMI status of a logged message -> logging level
_LEVELS = {fmi2OK: logging.DEBUG, fmi2Warning: logging.WARNING, fmi2Discard: logging.WARNING,
           fmi2Error: logging.ERROR, fmi2Fatal: logging.CRITICAL}

#: FMI type -> (ctypes element type of the value array, getter name, setter name)
_TYPES = {
    "Real": (fmi2Real, "fmi2GetReal", "fmi2SetReal"),
    "Integer": (fmi2Integer, "fmi2GetInteger", "fmi2SetInteger"),
    "Enumeration": (fmi2Integer, "fmi2GetInteger", "fmi2SetInteger"),
    "Boolean": (fmi2Integer, "fmi2GetBoolean", "fmi2SetBoolean"),  # fmi2Boolean is an int
}


def address(function) -> int:
    """The address of a ctypes function."""
    return ctypes.cast(function, ctypes.c_void_p).value


@dataclass(frozen=True)
class Call:
    """One FMI get or set call by addresses: ``function(component, vrs, n, values)``;
    ``real``: the values are fmi2Real (else fmi2Integer or fmi2Boolean, C ints)."""

    function: int
    component: int
    vrs: int
    n: int
    values: int
    real: bool


def value_array(kind: str, n: int) -> ctypes.Array:
    """A zeroed ctypes array for ``n`` values of FMI type ``kind`` (Real, Integer, Boolean)."""
    return (_TYPES[kind][0] * n)()


class Batch:
    """Get or set a fixed list of variables of one type in one FMI call.

    ``values`` is the ctypes value array (or a view into one, see :func:`view`) that ``read``
    fills and ``write`` sends.
    """

    __slots__ = ("_component", "_get", "_n", "_set", "_vrs", "names", "values")

    def __init__(self, instance: Instance, names: list[str], values: ctypes.Array):
        kinds = {instance.vars[n].type for n in names}
        if len(kinds) != 1 or not kinds <= _TYPES.keys():
            raise ValueError(f"{instance.name}: a batch needs variables of one type out of "
                             f"{sorted(_TYPES)}, got {sorted(kinds)} for {names}")
        _, getter, setter = _TYPES[kinds.pop()]
        self.names = list(names)
        self.values = values
        self._n = ctypes.c_size_t(len(names))
        self._vrs = (fmi2ValueReference * len(names))(
            *(instance.vars[n].value_reference for n in names))
        self._component = instance.component
        self._get, self._set = instance.function(getter), instance.function(setter)

    def read(self) -> None:
        status = self._get(self._component, self._vrs, self._n, self.values)
        if status > fmi2Warning:
            raise FMICallException(function=self._get.__name__, status=status)

    def write(self) -> None:
        status = self._set(self._component, self._vrs, self._n, self.values)
        if status > fmi2Warning:
            raise FMICallException(function=self._set.__name__, status=status)

    def call(self, write: bool) -> Call:
        """The :meth:`write` (``write``) or :meth:`read` call as a :class:`Call`."""
        return Call(address(self._set if write else self._get), self._component.value,
                    ctypes.addressof(self._vrs), self._n.value, ctypes.addressof(self.values),
                    self.values._type_ is fmi2Real)


def element(array: ctypes.Array, index: int) -> int:
    """The address of ``array[index]``."""
    return ctypes.addressof(array) + index * ctypes.sizeof(array._type_)


def view(array: ctypes.Array, start: int, n: int) -> ctypes.Array:
    """The ``n`` elements of ``array`` from index ``start``, sharing its memory."""
    return (array._type_ * n).from_buffer(array, start * ctypes.sizeof(array._type_))


class InstantiationError(BikefmuError, RuntimeError):
    """fmi2Instantiate returned NULL: ``message`` is the FMU's own last log message (e.g. the
    exception of a Python FMU's slave module), ``unzipdir`` the FMU's extracted files."""

    def __init__(self, message: str, unzipdir: str):
        super().__init__(message)
        self.message = message
        self.unzipdir = unzipdir


class Instance:
    """One running FMU (instantiated on construction, InstantiationError if the FMU refuses;
    :meth:`close` frees it); ``stop_variables``: its Boolean outputs named by
    ``experiment.stop_when``; ``asks_terminated``: :meth:`terminated` asks the FMU (else it is
    False without a call)."""

    def __init__(self, comp: Component, stop_variables: tuple[str, ...] = (),
                 asks_terminated: bool = False):
        self.comp = comp
        self.name = comp.name
        self.N = comp.step_multiple
        self.vars = comp.variables
        self.messages: collections.deque[tuple[int, int, str]] = collections.deque(maxlen=50)
        #: the number of messages logged (a ctypes long: the compiled loop reads it)
        self.message_count = ctypes.c_long(0)
        self.fatal = False
        self.fmu: FMU2Slave | None = None
        self.unzipdir = str(unpacked(comp.fmu))
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(self._callbacks))
        _INSTANCES[comp.name] = self
        try:
            self.fmu = FMU2Slave(guid=comp.guid, unzipDirectory=self.unzipdir,
                                 modelIdentifier=comp.model_identifier, instanceName=comp.name)
        except Exception as exc:  # noqa: BLE001 - FMPy's bare Exception: a library not loaded
            raise InstantiationError(f"its binary does not load ({exc})", self.unzipdir) \
                from None
        try:
            self.fmu.instantiate(callbacks=self._callbacks, loggingOn=True)
        except Exception:  # FMPy raises a bare Exception for a NULL fmi2Component
            if self.fmu.component:
                raise
            self.fmu.freeLibrary()
            self.fmu = None
            raise InstantiationError(self.last_error(), self.unzipdir) from None
        # the FMU's shared library once more, for functions without argtypes (Instance.function)
        self._library = type(self.fmu.dll)(self.fmu.dll._name)
        self.component = ctypes.c_void_p(self.fmu.component)
        self._do_step = self.function("fmi2DoStep")
        self._boolean_status = self.function("fmi2GetBooleanStatus") if asks_terminated else None
        #: the Boolean outputs of the stop rules (read by :meth:`stop_rule` after each step)
        self.stop_variables = tuple(stop_variables)
        self._stop = None
        if stop_variables:
            self._stop = Batch(self, list(stop_variables),
                               value_array("Boolean", len(stop_variables)))

    # --- messages ---------------------------------------------------------------------------

    def _log(self, _env, instance_name, status, _category, message):
        # FMPy's native logger proxy keeps one Python callback for all instances, so the
        # message goes to the component named by the FMU's instanceName.
        name = instance_name.decode("utf-8", "replace") if isinstance(instance_name, bytes) else ""
        _INSTANCES.get(name, self)._record(status, message)

    def _record(self, status, message):
        text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
        self.messages.append((self.n_messages, status, " ".join(text.split())))
        self.message_count.value += 1
        log.log(_LEVELS.get(status, logging.INFO), "%s: %s", self.name, text)

    @property
    def n_messages(self) -> int:
        """The number of messages logged so far."""
        return self.message_count.value

    def last_error(self, since: int = -1) -> str:
        """The component's own error message logged since message number ``since``.

        Prefers the first message of status warning or worse that is not pythonfmu's generic
        report of a Python exception; falls back to the last message.
        """
        recent = [m for m in self.messages if m[0] >= since] or list(self.messages)[-1:]
        if not recent:
            return "no message"
        own = [t for _, st, t in recent
               if st >= fmi2Warning and not t.startswith("Fatal py exception")]
        return own[0] if own else recent[-1][2]

    # --- FMI calls --------------------------------------------------------------------------

    def set(self, name: str, value: Any) -> None:
        """Set one variable (any type) through FMPy."""
        v = self.vars[name]
        vr = [v.value_reference]
        if v.type == "Real":
            self.fmu.setReal(vr, [float(value)])
        elif v.type in ("Integer", "Enumeration"):
            self.fmu.setInteger(vr, [int(v.fmi_value(value))])
        elif v.type == "Boolean":
            self.fmu.setBoolean(vr, [bool(value)])
        else:
            self.fmu.setString(vr, [str(value)])

    def get(self, name: str) -> Any:
        """Get one variable (any type) through FMPy."""
        v = self.vars[name]
        vr = [v.value_reference]
        if v.type == "Real":
            return self.fmu.getReal(vr)[0]
        if v.type in ("Integer", "Enumeration"):
            return self.fmu.getInteger(vr)[0]
        if v.type == "Boolean":
            return self.fmu.getBoolean(vr)[0]
        return self.fmu.getString(vr)[0]

    def enter_initialization(self, start: float, stop: float) -> None:
        """setupExperiment, enterInitializationMode, the start values."""
        self.fmu.setupExperiment(startTime=start, stopTime=stop)
        self.fmu.enterInitializationMode()
        for name, value in self.comp.start.items():
            self.set(name, value)

    def initialize(self, start: float, stop: float) -> None:
        """:meth:`enter_initialization` then :meth:`exit_initialization` (no values passed)."""
        self.enter_initialization(start, stop)
        self.exit_initialization()

    def exit_initialization(self) -> None:
        """exitInitializationMode (``fatal`` set if it returns fmi2Fatal)."""
        try:
            self.fmu.exitInitializationMode()
        except FMICallException as exc:
            self.fatal = exc.status == fmi2Fatal
            raise

    def function(self, name: str):
        """The FMU's FMI function ``name`` returning fmi2Status, with no argtypes: call it with
        ctypes objects only (``component``, ctypes arrays, c_size_t, c_double)."""
        f = getattr(self._library, name)
        f.restype = ctypes.c_int
        return f

    def do_step(self, t: float, h: float) -> None:
        """fmi2DoStep(t, h, noSetFMUStatePriorToCurrentPoint = true); FMICallException if worse
        than fmi2Warning (``fatal`` is then set for fmi2Fatal)."""
        status = self._do_step(self.component, ctypes.c_double(t), ctypes.c_double(h), _TRUE)
        if status > fmi2Warning:
            self.fatal = status == fmi2Fatal
            raise FMICallException(function="fmi2DoStep", status=status)

    @property
    def do_step_address(self) -> int:
        """The address of the FMU's fmi2DoStep."""
        return address(self._do_step)

    @property
    def stop_call(self) -> Call | None:
        """The read of :meth:`stop_rule` as a :class:`Call`, None without stop variables."""
        return None if self._stop is None else self._stop.call(write=False)

    def stop_into(self, values: ctypes.Array) -> None:
        """Let :meth:`stop_rule` read into ``values`` (one element per stop variable, e.g. a
        run of slots of a table)."""
        self._stop.values = values

    def stop_rule(self) -> str | None:
        """The first stop variable that is true (all read now, in one call), None if none is
        or the component has none (no call then)."""
        if self._stop is None:
            return None
        self._stop.read()
        return next((n for n, v in zip(self.stop_variables, self._stop.values) if v), None)

    @property
    def status_address(self) -> int:
        """The address of the FMU's fmi2GetBooleanStatus, 0 unless ``asks_terminated``."""
        return 0 if self._boolean_status is None else address(self._boolean_status)

    def terminated(self) -> bool:
        """fmi2GetBooleanStatus(fmi2Terminated): the FMU asks to end the simulation (asked
        after doStep returned fmi2Discard); False if the FMU does not answer, and without a
        call unless ``asks_terminated``."""
        if self._boolean_status is None:
            return False
        value = fmi2Boolean(0)
        status = self._boolean_status(self.component, ctypes.c_int(fmi2Terminated), byref(value))
        return status <= fmi2Warning and bool(value.value)

    def close(self) -> None:
        if self.fmu is not None:
            if not self.fatal:
                try:
                    self.fmu.terminate()
                except FMICallException as exc:  # after a failure terminate may be refused
                    log.debug("%s: terminate: %s", self.name, exc)
            self.fmu.freeInstance()
