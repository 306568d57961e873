"""The records of the compiled loop's program, as ctypes structures: one definition with
``cosim/engine/_loop.h``.

Each structure has the fields of the C record of the same name, in order, with the C types
(``Function``, pointers: ``c_void_p``; ``Py_ssize_t``: ``c_ssize_t``; ``size_t``: ``c_size_t``;
``long``: ``c_long``; ``int``: ``c_int``).  :func:`check_layout` compares their sizes and
field offsets and sizes with those the extension reports (``_loop.layout()``, from ``sizeof``
and ``offsetof``); :mod:`cosim.engine.compiled` checks at import, so a record changed on one side
only stops the import with a :class:`LayoutError` instead of running a wrong program.  The
meaning of every field is documented in ``_loop.h``.
"""

from __future__ import annotations

import ctypes
from ctypes import c_double, c_int, c_long, c_size_t, c_ssize_t, c_void_p

from fmukit.errors import BikefmuError


class LayoutError(BikefmuError, ImportError):
    """A record of :data:`RECORDS` differs from the C record (``_loop.layout()``)."""


class Component(ctypes.Structure):
    _fields_ = [("do_step", c_void_p), ("component", c_void_p), ("N", c_long),
                ("get_stop", c_void_p), ("stop_vrs", c_void_p), ("n_stop", c_size_t),
                ("stop", c_void_p), ("get_status", c_void_p), ("messages", c_void_p)]


class Op(ctypes.Structure):
    _fields_ = [("kind", c_int), ("owner", c_int), ("real", c_int), ("call", c_void_p),
                ("component", c_void_p), ("vrs", c_void_p), ("n", c_size_t),
                ("values", c_void_p), ("first", c_ssize_t), ("count", c_ssize_t),
                ("line", c_ssize_t), ("source", c_void_p)]


class Entry(ctypes.Structure):
    _fields_ = [("kind", c_int), ("index", c_ssize_t), ("source", c_void_p),
                ("line", c_ssize_t), ("get", c_void_p), ("component", c_void_p),
                ("vr", c_void_p)]


class Line(ctypes.Structure):
    _fields_ = [("values", c_void_p), ("length", c_ssize_t), ("head", c_ssize_t)]


class Column(ctypes.Structure):
    _fields_ = [("address", c_void_p), ("real", c_int)]


class Visit(ctypes.Structure):
    _fields_ = [("component", c_int), ("first", c_ssize_t), ("count", c_ssize_t)]


class Stop(ctypes.Structure):
    """Why ``_loop.run`` returned: ``code`` (STOP_*), the point ``k``, the ``rows`` written,
    and the failure's ``component`` (index), ``status``, ``rule`` (the index of its stop
    variable found true, -1 if none) and ``mark`` (its number of messages before the step)."""

    _fields_ = [("code", c_int), ("component", c_int), ("status", c_int), ("rule", c_int),
                ("mark", c_long), ("k", c_long), ("rows", c_ssize_t)]


class Loop(ctypes.Structure):
    _fields_ = [("scheme", c_int), ("t0", c_double), ("h", c_double), ("n", c_long),
                ("sigint", c_void_p), ("fatal", c_void_p), ("components", c_void_p),
                ("ops", c_void_p), ("entries", c_void_p), ("lines", c_void_p),
                ("columns", c_void_p), ("visits", c_void_p), ("n_components", c_ssize_t),
                ("n_ops", c_ssize_t), ("n_entries", c_ssize_t), ("n_lines", c_ssize_t),
                ("n_columns", c_ssize_t), ("n_visits", c_ssize_t)]


#: C record name -> its structure
RECORDS: dict[str, type[ctypes.Structure]] = {
    r.__name__: r for r in (Component, Op, Entry, Line, Column, Visit, Stop, Loop)}


def check_layout(records: dict[str, type[ctypes.Structure]],
                 layout: dict[str, tuple[int, dict[str, tuple[int, int]]]]) -> None:
    """LayoutError (one line, naming the record and the field) unless every structure of
    ``records`` has the size, the field names and every field's offset and size of the C
    record of its name in ``layout`` ({name: (sizeof, {field: (offsetof, sizeof)})}), and both
    name the same records."""
    if set(records) != set(layout):
        raise LayoutError(f"the compiled loop's records differ from _loop.h: only in C: "
                          f"{sorted(set(layout) - set(records))}, only in Python: "
                          f"{sorted(set(records) - set(layout))}")
    for name, record in records.items():
        size, c_fields = layout[name]
        fields = {f[0]: (getattr(record, f[0]).offset, getattr(record, f[0]).size)
                  for f in record._fields_}
        for field in sorted(set(fields) | set(c_fields), key=lambda f: c_fields.get(f, (-1,))):
            if fields.get(field) != c_fields.get(field):
                raise LayoutError(f"the compiled loop's record {name} differs from _loop.h: "
                                  f"field {field!r} (offset, size) {c_fields.get(field)} in C, "
                                  f"{fields.get(field)} in Python")
        if ctypes.sizeof(record) != size:
            raise LayoutError(f"the compiled loop's record {name} differs from _loop.h: "
                              f"{size} bytes in C, {ctypes.sizeof(record)} in Python")


def array(record: type[ctypes.Structure], items: list) -> ctypes.Array:
    """A ctypes array of the records ``items``."""
    return (record * len(items))(*items)
