"""Variable tables: every FMI variable of an FMU declared once (standard library only).

A table is a tuple of :class:`Variable` in value-reference order.  The FMU's slave registers
its variables from it (:func:`fmukit.slave.register_table`) and checks parameter
values with it, the build writes the units, ranges, enumerations and output dependencies of
``modelDescription.xml`` from it, and the native builds, the Modelica export and the tests
read it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from .errors import BikefmuError

CAUSALITIES = ("parameter", "input", "output")
TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration")


class RangeError(BikefmuError, ValueError):
    """A value outside the allowed range of its variable; the message names both."""


# The predicates of allowed parameter values.  They are written in the restricted subset of
# Python that fmu_controller.codegen.native_law translates to C (float argument, comparisons,
# math.isfinite), so that the native FMUs check with the same definitions.

def is_finite(v: float) -> bool:
    """``v`` is a finite real number."""
    return math.isfinite(v)


def is_finite_positive(v: float) -> bool:
    """``v`` is finite and > 0."""
    return math.isfinite(v) and v > 0.0


def is_finite_nonnegative(v: float) -> bool:
    """``v`` is finite and >= 0."""
    return math.isfinite(v) and v >= 0.0


def is_positive(v: float) -> bool:
    """``v > 0`` (``inf`` allowed, NaN fails)."""
    return v > 0.0


@dataclass(frozen=True)
class Item:
    """An item of an :class:`Enumeration`: its name and what it means."""

    name: str
    description: str


@dataclass(frozen=True)
class Enumeration:
    """An FMI 2.0 enumeration type (``TypeDefinitions/SimpleType``): ``name`` is the
    ``declaredType`` of its variables; the values of its ``items`` are 1, 2, ... in their order
    (as Modelica numbers the literals of an enumeration).

    In the FMUs a variable of the type is read and set as its value (fmi2Get/SetInteger); in
    the project's Python code it is its item name.
    """

    name: str
    description: str
    items: tuple[Item, ...]

    @property
    def names(self) -> tuple[str, ...]:
        """The item names, in value order."""
        return tuple(item.name for item in self.items)

    def value(self, name: str) -> int:
        """The value of the item ``name``; KeyError if there is none."""
        if name not in self.names:
            raise KeyError(f"{self.name} has no item {name!r}; allowed: {self.allowed}")
        return self.names.index(name) + 1

    def name_of(self, value: int) -> str | None:
        """The name of the item of value ``value``, None if there is none."""
        return self.names[value - 1] if 1 <= value <= len(self.items) else None

    @property
    def allowed(self) -> str:
        """The allowed values in words: ``one of 'a' (1), 'b' (2)``."""
        return "one of " + ", ".join(f"{name!r} ({i})" for i, name in enumerate(self.names, 1))


@dataclass(frozen=True)
class Variable:
    """One FMI variable.

    ``unit`` is the FMI unit of a Real ("1" when dimensionless); ``start`` the start value of
    a parameter or input (outputs have none: ``initial = calculated``); ``allowed`` the
    allowed values in words and ``check`` their predicate (parameters); ``depends_on`` the
    inputs an output depends on directly; ``initial_depends_on`` the inputs and parameters
    its value in initialization mode depends on (None: all of them).

    ``minimum`` and ``maximum`` (None: unbounded) are the bounds of the allowed range, the
    ``min``/``max`` of modelDescription.xml: ``check`` refuses every value outside them (it may
    refuse more, e.g. a bound itself or values ruled out by other parameters).  An Enumeration
    has its ``enumeration``; its ``start`` and values are item names.

    Raises ValueError (naming the variable) for an unknown causality or type, a unit on a
    non-Real, a missing enumeration, a start outside the bounds or not an item, or a ``check``
    that accepts a value just outside a bound.
    """

    name: str
    causality: str
    description: str
    type: str = "Real"
    unit: str = ""
    start: Any = None
    allowed: str = ""
    check: Callable[[Any], bool] | None = None
    depends_on: tuple[str, ...] = ()
    initial_depends_on: tuple[str, ...] | None = None
    tunable: bool = False
    minimum: float | None = None
    maximum: float | None = None
    enumeration: Enumeration | None = None

    def __post_init__(self) -> None:
        if self.causality not in CAUSALITIES or self.type not in TYPES:
            raise ValueError(f"{self.name}: causality {self.causality!r} / type {self.type!r}")
        if self.tunable and self.causality != "parameter":
            raise ValueError(f"{self.name}: only a parameter can be tunable")
        if (self.type == "Real") != bool(self.unit):
            raise ValueError(f"{self.name}: a unit is required on Real variables only")
        if (self.type == "Enumeration") != (self.enumeration is not None):
            raise ValueError(f"{self.name}: an enumeration is required on Enumerations only")
        if self.enumeration is not None and self.start is not None \
                and self.start not in self.enumeration.names:
            raise ValueError(f"{self.name}: start {self.start!r} is not an item of "
                             f"{self.enumeration.name}")
        self._check_bounds()

    def _check_bounds(self) -> None:
        """ValueError unless start is within the bounds and check refuses beyond them."""
        for bound, direction in ((self.minimum, -1), (self.maximum, 1)):
            if bound is None:
                continue
            if self.type not in ("Real", "Integer"):
                raise ValueError(f"{self.name}: bounds are for Real and Integer variables only")
            if self.start is not None and (self.start - bound) * direction > 0:
                raise ValueError(f"{self.name}: start {self.start!r} is outside [{self.minimum},"
                                 f" {self.maximum}]")
            beyond = bound + direction if self.type == "Integer" else \
                math.nextafter(bound, direction * math.inf)
            if self.check is not None and self.check(beyond):
                raise ValueError(f"{self.name}: check accepts {beyond!r}, beyond the bound "
                                 f"{bound!r}")

    @property
    def variability(self) -> str:
        """FMI variability: tunable or fixed parameters, continuous Reals, discrete otherwise."""
        if self.causality == "parameter":
            return "tunable" if self.tunable else "fixed"
        return "continuous" if self.type == "Real" else "discrete"

    @property
    def fmi_description(self) -> str:
        """The description in modelDescription.xml: the text, the unit and the allowed range."""
        text = f"{self.description} [{self.unit}]" if self.unit else self.description
        return f"{text}; {self.allowed}." if self.allowed else text

    def validate(self, value: Any) -> None:
        """Raise RangeError unless ``value`` has the variable's type and passes ``check``."""
        if self.type == "Real":
            ok = isinstance(value, int | float) and not isinstance(value, bool) \
                and not math.isnan(value)
        elif self.type == "Integer":
            ok = isinstance(value, int) and not isinstance(value, bool)
        elif self.type == "Enumeration":
            ok = isinstance(value, str) and value in self.enumeration.names
        else:
            ok = isinstance(value, {"Boolean": bool, "String": str}[self.type])
        if not ok or (self.check is not None and not self.check(value)):
            unit = f" {self.unit}" if self.unit else ""
            raise RangeError(f"{self.name} = {value!r}{unit} is out of range: must be "
                             f"{self.allowed}")


def named(table: Iterable[Variable]) -> dict[str, Variable]:
    """{name: variable} of a table, in table order."""
    return {v.name: v for v in table}


def of_causality(table: Iterable[Variable], causality: str) -> tuple[Variable, ...]:
    """The variables of one causality, in table order."""
    return tuple(v for v in table if v.causality == causality)


def units(table: Iterable[Variable]) -> dict[str, str]:
    """{name: FMI unit} of every Real variable."""
    return {v.name: v.unit for v in table if v.type == "Real"}


def dependencies(table: Iterable[Variable]) -> dict[str, tuple[str, ...]]:
    """{output name: the inputs it depends on directly}."""
    return {v.name: v.depends_on for v in table if v.causality == "output"}


def initial_dependencies(table: Iterable[Variable]) -> dict[str, tuple[str, ...] | None]:
    """{output name: the inputs and parameters its initial value depends on (None: all)}."""
    return {v.name: v.initial_depends_on for v in table if v.causality == "output"}
