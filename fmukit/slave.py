"""Runtime support of the project's pythonfmu 0.7.0 slaves: the values of a variable table, the
FMI life cycle, refusals, the exception guard and fast variable access.

Bundled into every Python FMU (as part of its copy of ``fmukit``), so that the FMU
needs nothing from this project at run time.

Status contract (the same as the native FMUs'): a call that is refused and leaves the instance
usable (a fixed parameter or an output set, a tunable parameter set out of its range, an
unknown value reference, invalid parameters at fmi2ExitInitializationMode, a call out of the
FMI 2.0 life cycle, doStep from another time than the instance's) raises :class:`RefusedCall`, which the project's export library
(``export_library.py``) reports as fmi2Error with the message; any other exception is
fmi2Fatal.  An FMU that carries pythonfmu's own library (:data:`PATCHED_LIBRARY` false; it
reports every exception as fmi2Fatal and ends the instance) logs the refusals of sets and of
life-cycle calls instead (the call returns fmi2OK, doStep fmi2Discard), fails with fmi2Fatal
on invalid parameters and unknown value references in gets, and its methods are
:func:`guarded`.
"""

from __future__ import annotations

import ctypes
import functools
import math
import sys
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pythonfmu import (
    Boolean,
    Fmi2Causality,
    Fmi2Initial,
    Fmi2Variability,
    Integer,
    Real,
    String,
)
from pythonfmu.enums import Fmi2Status

from .errors import BikefmuError
from .table import Variable

#: the pythonfmu class of each FMI type (an Enumeration is get and set as an Integer)
_CLASSES = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String,
            "Enumeration": Integer}


def _fmi_platform() -> str:
    """The FMI platform name of this process: linux64, win64, darwin64, ..."""
    system = {"win32": "win", "darwin": "darwin"}.get(sys.platform, "linux")
    return f"{system}{64 if sys.maxsize > 2**32 else 32}"


#: the marker of the export library beside this module (``export_library.MARKER``)
MARKER = Path(__file__).with_name("export_library.txt")


def export_library(marker: Path = MARKER) -> str:
    """The export library of this FMU's binary for this platform, from the marker written by
    the build (lines ``<platform> <library> <version>``): ``"bikefmu"`` (the project's build)
    or ``"pythonfmu"`` (also without a marker)."""
    if marker.is_file():
        for line in marker.read_text(encoding="ascii").splitlines():
            fields = line.split()
            if len(fields) >= 2 and fields[0] == _fmi_platform():
                return fields[1]
    return "pythonfmu"


#: the binary is the project's export library (refusals are fmi2Error, see the module doc)
PATCHED_LIBRARY = export_library() == "bikefmu"

#: fmi2Error, the status the project's export library reports for a RefusedCall
FMI2_ERROR = 3


class RefusedCall(BikefmuError):
    """A call the slave refuses, its state unchanged: fmi2Error with this message (the export
    library reads ``fmi2_status``)."""

    fmi2_status = FMI2_ERROR


#: the phases of the FMI 2.0 co-simulation life cycle (those of the native FMUs)
INSTANTIATED, INITIALIZATION, STEP_MODE, TERMINATED = PHASES = (
    "instantiated", "initialization mode", "step mode", "terminated")


@dataclass(frozen=True)
class Transition:
    """An FMI life-cycle function: the phases it is allowed in, the phase after it succeeded
    (None: unchanged) and what the method returns when refused under pythonfmu's own library."""

    function: str
    allowed: tuple[str, ...]
    after: str | None
    refused: Any = None


#: slave method -> its FMI function (fmi2Reset makes a new slave object: instantiated)
LIFE_CYCLE = {
    "setup_experiment": Transition("fmi2SetupExperiment", (INSTANTIATED,), None),
    "enter_initialization_mode": Transition("fmi2EnterInitializationMode", (INSTANTIATED,),
                                            INITIALIZATION),
    "exit_initialization_mode": Transition("fmi2ExitInitializationMode", (INITIALIZATION,),
                                           STEP_MODE),
    "do_step": Transition("fmi2DoStep", (STEP_MODE,), None, refused=False),
    "terminate": Transition("fmi2Terminate", PHASES, TERMINATED),
}

#: doStep(t, h) must start at the instance's time to within this fraction of |time| + |h|
TIME_TOLERANCE = 1e-9


def register_table(slave, table: Iterable[Variable], getter: Callable[[Variable], Callable],
                   setter: Callable[[Variable], Callable]) -> None:
    """Register every variable of ``table`` with the pythonfmu ``slave``, in table order (the
    value references are the table positions), with the accessors ``getter(v)``, ``setter(v)``.
    Outputs are ``initial = calculated``: in initialization mode the slave's getters give those
    of the initial state; the model description gets no start value for them and lists them in
    ``ModelStructure/InitialUnknowns`` (``fmukit.model_description``)."""
    for v in table:
        extra = {"initial": Fmi2Initial.calculated} if v.causality == "output" else {}
        slave.register_variable(_CLASSES[v.type](
            v.name, causality=Fmi2Causality[v.causality],
            variability=Fmi2Variability[v.variability], description=v.fmi_description,
            getter=getter(v), setter=setter(v), **extra))


_CONVERT = {"Real": float, "Integer": int, "Boolean": bool, "String": str}


class TableValues:
    """The parameter and input values of a slave, with the variables of its table registered,
    and its phase of the FMI life cycle (:data:`PHASES`).

    Inputs (``inputs``, in table order) may be set at any time; parameters (``parameters``)
    until :attr:`initialized`, then only the tunable ones (a set of a fixed one is refused);
    setting an output is refused.  Outputs are read through ``outputs`` ({name: getter}).  An
    Enumeration parameter is held as its item name and read and set as the item's value (a
    value that is no item's is held as it is, for the parameter check to refuse).

    A tunable parameter set after initialization is passed to ``tune(name, value)`` first
    (the slave's model checks it and takes it, from then on); its ValueError or TypeError
    refuses the set (the message of the initialization's check, the value kept), otherwise
    the value is stored.
    """

    def __init__(self, slave, table: Iterable[Variable], outputs: Mapping[str, Callable],
                 tune: Callable[[str, Any], None] | None = None):
        self.slave = slave
        self._tune = tune
        table = tuple(table)
        self.input_names = tuple(v.name for v in table if v.causality == "input")
        self.inputs = [float(v.start) for v in table if v.causality == "input"]
        self.parameters: dict[str, Any] = {v.name: v.start for v in table
                                           if v.causality == "parameter"}
        self.initialized = False
        self.phase = INSTANTIATED
        self._outputs = outputs
        register_table(slave, table, self._getter, self._setter)

    def input(self, name: str) -> float:
        """The value of input ``name``."""
        return self.inputs[self.input_names.index(name)]

    def _text(self, message: str) -> str:
        return f"{self.slave.modelName}: {message}"

    def log_error(self, message: str) -> None:
        """Log ``message`` as an error, prefixed with the model name."""
        self.slave.log(self._text(message), Fmi2Status.error)

    def failure(self, message: str) -> RefusedCall:
        """The exception that makes the current call fail with ``message`` (prefixed with the
        model name): fmi2Error, or fmi2Fatal under pythonfmu's own library (the message is then
        logged too, as that library reports a generic text)."""
        if not PATCHED_LIBRARY:
            self.log_error(message)
        return RefusedCall(self._text(message))

    def refuse(self, *messages: str) -> None:
        """Refuse the current call for ``messages``: log all but the last and raise
        :class:`RefusedCall` with it (fmi2Error); under pythonfmu's own library log them all and
        return (module doc)."""
        for message in messages if not PATCHED_LIBRARY else messages[:-1]:
            self.log_error(message)
        if PATCHED_LIBRARY:
            raise RefusedCall(self._text(messages[-1]))

    def start(self, model: Callable[[], Any]) -> Any:
        """fmi2ExitInitializationMode: ``model()`` (the parameters' model), then initialized;
        its ValueError or TypeError is a :meth:`failure` naming the parameter."""
        try:
            started = model()
        except (ValueError, TypeError) as exc:
            raise self.failure(f"invalid parameter: {exc}") from None
        self.initialized = True
        return started

    def refuse_step(self, t: float, h: float) -> bool:
        """Whether fmi2DoStep(t, h) must return fmi2Discard with the state unchanged (the reason
        logged): non-finite t or h, h <= 0, or a non-finite input."""
        refusal = None
        if not (math.isfinite(t) and math.isfinite(h)) or h <= 0.0:
            refusal = (f"doStep refused: communication step size h = {h!r} at t = {t!r}; "
                       "allowed: finite t and finite h > 0")
        else:
            for name, value in zip(self.input_names, self.inputs):
                if not math.isfinite(value):
                    refusal = (f"doStep refused at t = {t!r}: input {name} = {value!r} is not "
                               "finite; state unchanged")
                    break
        if refusal is not None:
            self.log_error(refusal)
        return refusal is not None

    def state(self) -> dict[str, Any]:
        """The values as JSON-able data (for the FMU state)."""
        return {"inputs": dict(zip(self.input_names, self.inputs)),
                "parameters": dict(self.parameters), "initialized": self.initialized}

    def restore(self, state: Mapping[str, Any]) -> None:
        """Restore a :meth:`state`; the phase becomes step mode if the state is initialized,
        else instantiated (initialization mode stays)."""
        self.inputs = [float(state["inputs"][name]) for name in self.input_names]
        self.parameters = dict(state["parameters"])
        self.initialized = bool(state["initialized"])
        if self.initialized:
            self.phase = STEP_MODE
        elif self.phase != INITIALIZATION:
            self.phase = INSTANTIATED

    def _getter(self, v: Variable) -> Callable:
        name = v.name
        if v.causality == "output":
            return self._outputs[name]
        if v.causality == "input":
            i = self.input_names.index(name)
            return lambda: self.inputs[i]
        if v.type == "Enumeration":
            return lambda: self._enumeration_value(v)
        convert = _CONVERT[v.type]
        return lambda: convert(self.parameters[name])

    def _enumeration_value(self, v: Variable) -> int:
        """The FMI value of the Enumeration parameter ``v`` (module doc)."""
        held = self.parameters[v.name]
        return v.enumeration.value(held) if isinstance(held, str) else int(held)

    def _setter(self, v: Variable) -> Callable:
        """The setter of ``v``: None, or the message why the value is refused."""
        name = v.name
        if v.causality == "input":
            i = self.input_names.index(name)

            def set_input(value):
                self.inputs[i] = float(value)
            return set_input
        if v.causality == "output":
            return lambda value: f"Output {name} cannot be set (value {value!r} ignored)."

        tunable = v.tunable and self._tune is not None

        def set_parameter(value):
            if self.initialized and not tunable:
                kept = self._getter(v)() if v.enumeration is not None else self.parameters[name]
                return (f"Parameter {name} is fixed: setting it to {value!r} after "
                        f"initialization is refused (value kept: {kept!r}).")
            if self.initialized:
                try:
                    self._tune(name, value)
                except (ValueError, TypeError) as exc:
                    return (f"invalid parameter: {exc} (value kept: "
                            f"{self.parameters[name]!r})")
            self.parameters[name] = value if v.enumeration is None else \
                v.enumeration.name_of(value) or value
            return None
        return set_parameter


def balance_exception_cleanup(slave) -> None:
    """Take one extra reference to the objects pythonfmu's binary releases on a Python exception.

    When a slave method raises, the pythonfmu 0.7.0 export library turns the exception into
    fmi2Fatal and releases its references to the slave instance, its class and its log queue,
    without forgetting them, so fmi2FreeInstance releases them a second time and corrupts the
    interpreter (a segfault at a later garbage collection).  One extra reference per exception
    balances that.  The project's export library does not release them: with it (see
    :data:`PATCHED_LIBRARY`) this is not called.
    """
    for obj in (slave, type(slave), slave.log_queue):
        ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))


def guarded(method: Callable) -> Callable:
    """Wrap a method called by the FMU library so that an exception does not corrupt Python:
    under pythonfmu's own library, :func:`balance_exception_cleanup`; the method itself under
    the project's."""
    if PATCHED_LIBRARY:
        return method

    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        try:
            return method(self, *args, **kwargs)
        except BaseException:
            balance_exception_cleanup(self)
            raise
    return wrapper


def in_life_cycle(name: str, method: Callable) -> Callable:
    """``method`` (the slave's ``name``, a key of :data:`LIFE_CYCLE`) refused outside its
    phases, then the phase advanced; fmi2DoStep(t, h) is also refused unless t is the slave's
    time ``_time`` (within :data:`TIME_TOLERANCE`; non-finite t or h are the step's refusals)."""
    transition = LIFE_CYCLE[name]

    @functools.wraps(method)
    def wrapper(self, *args):
        values = self._values
        if values.phase not in transition.allowed:
            values.refuse(f"{transition.function} not allowed when the instance is "
                          f"{values.phase}")
            return transition.refused
        if name == "do_step":
            t, h = args
            now = self._time
            if math.isfinite(t) and math.isfinite(h) and \
                    abs(t - now) > TIME_TOLERANCE * (abs(now) + abs(h)):
                values.refuse(f"doStep refused: currentCommunicationPoint = {t!r} is not the "
                              f"time of the instance, {now!r}")
                return transition.refused
        result = method(self, *args)
        if transition.after is not None:
            values.phase = transition.after
        return result
    return wrapper


def _accessors(slave, kind: str) -> tuple[dict, dict]:
    """({value reference: getter}, {value reference: setter}) of the slave's ``kind`` variables
    (the pythonfmu class name: Real, Integer, Boolean, String), built at the first call."""
    cache = slave.__dict__.setdefault("_bikefmu_accessors", {})
    if kind not in cache:
        found = [(vr, v) for vr, v in slave.vars.items() if type(v).__name__ == kind]
        cache[kind] = ({vr: v.getter for vr, v in found}, {vr: v.setter for vr, v in found})
    return cache[kind]


def get_values(kind: str) -> Callable:
    """The slave's ``get_<kind>`` (kind: Real, Integer, Boolean, String) with the getters
    looked up once; a value reference that is not a ``kind`` variable is refused."""
    convert = _CONVERT[kind]

    def get(self, vrs):
        getters = _accessors(self, kind)[0]
        try:
            return [convert(getters[vr]()) for vr in vrs]
        except KeyError:
            missing = next((vr for vr in vrs if vr not in getters), None)
            if missing is None:
                raise
        raise self._values.failure(f"fmi2Get{kind}: no {kind} variable has value reference "
                                   f"{missing}")
    return get


def set_values(kind: str) -> Callable:
    """The slave's ``set_<kind>`` with the setters looked up once.  Every value is tried; the
    refusals (a value reference that is not a ``kind`` variable, a setter's message) are
    :meth:`TableValues.refuse`."""
    def set_(self, vrs, values):
        setters = _accessors(self, kind)[1]
        refusals = []
        for vr, value in zip(vrs, values):
            setter = setters.get(vr)
            refusal = setter(value) if setter is not None else \
                f"fmi2Set{kind}: no {kind} variable has value reference {vr}"
            if refusal is not None:
                refusals.append(refusal)
        if refusals:
            self._values.refuse(*refusals)
    return set_


def setup_experiment(self, start_time: float, stop_time=None, tolerance=None) -> None:
    """fmi2SetupExperiment: the slave's time ``_time`` (s) starts at ``start_time``."""
    self._time = float(start_time)


#: the generic Fmi2Slave entry points, which take no part in a slave's own logic
ENTRY_POINTS = ("enter_initialization_mode", "terminate", "get_real", "get_integer",
                "get_boolean", "get_string", "set_real", "set_integer", "set_boolean",
                "set_string")


def guard_entry_points(cls: type) -> type:
    """Class decorator: the FMI entry points of a slave class.

    The generic ones (``ENTRY_POINTS`` that it does not define itself) are the base's
    :func:`guarded`, get and set being :func:`get_values` and :func:`set_values`; every method
    of :data:`LIFE_CYCLE` is :func:`in_life_cycle`.  The slave keeps its :class:`TableValues`
    in ``_values`` and its time (the last communication point, s; 0, then
    :func:`setup_experiment`'s) in ``_time``.

    pythonfmu finds the slave class by its ``class Name(Fmi2Slave):`` line, which a decorator
    leaves as it is.
    """
    base = cls.__bases__[0]
    cls._time = 0.0
    if "setup_experiment" not in vars(cls):
        cls.setup_experiment = guarded(setup_experiment)
    accessors = {"get": get_values, "set": set_values}
    for name in ENTRY_POINTS:
        if name not in vars(cls):
            verb, _, kind = name.partition("_")
            method = accessors[verb](kind.capitalize()) if verb in accessors else \
                getattr(base, name)
            setattr(cls, name, guarded(method))
    for name in LIFE_CYCLE:
        setattr(cls, name, in_life_cycle(name, getattr(cls, name)))
    return cls
