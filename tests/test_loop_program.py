"""The compiled loop's program records (cosim.engine.program): one layout with _loop.h,
checked against the extension's sizeof/offsetof, with planted mismatches; the extension's
constants and its checks of a program's indices."""

from __future__ import annotations

import ctypes
import importlib
import re

import numpy as np
import pytest
from conftest import require_built

from cosim.engine import compiled, program
from cosim.engine.program import RECORDS, LayoutError, Loop, Op, Stop, check_layout


@pytest.fixture(autouse=True)
def _compiled_loop_built():
    require_built(compiled._loop, "the compiled loop (cosim.engine._loop)")


def test_the_records_are_those_of_the_extension():
    layout = compiled._loop.layout()
    assert set(layout) == set(RECORDS) == {"Component", "Op", "Entry", "Line", "Column",
                                           "Visit", "Stop", "Loop"}
    check_layout(RECORDS, layout)
    size, fields = layout["Op"]
    assert size == ctypes.sizeof(Op)
    assert fields["n"] == (Op.n.offset, ctypes.sizeof(ctypes.c_size_t))
    assert list(fields) == [f[0] for f in Op._fields_]


def _planted(record, fields):
    return {**RECORDS, record.__name__: type(record.__name__, (ctypes.Structure,),
                                             {"_fields_": fields})}


def test_a_planted_mismatch_is_refused_naming_the_record_and_field():
    layout = compiled._loop.layout()
    swapped = [f for f in Stop._fields_]
    swapped[4], swapped[5] = swapped[5], swapped[4]  # mark and k (both long) swapped
    long = ctypes.sizeof(ctypes.c_long)
    with pytest.raises(LayoutError, match=re.escape(
            f"record Stop differs from _loop.h: field 'mark' (offset, size) "
            f"({Stop.mark.offset}, {long}) in C, ({Stop.k.offset}, {long}) in Python")):
        check_layout(_planted(Stop, swapped), layout)
    # size_t -> int: the next field (a pointer) may keep its offset, the width differs
    narrow = [(n, ctypes.c_int if n == "n" else t) for n, t in Op._fields_]
    with pytest.raises(LayoutError, match=re.escape(
            f"record Op differs from _loop.h: field 'n' (offset, size) ({Op.n.offset}, "
            f"{ctypes.sizeof(ctypes.c_size_t)}) in C, ({Op.n.offset}, "
            f"{ctypes.sizeof(ctypes.c_int)}) in Python")):
        check_layout(_planted(Op, narrow), layout)
    with pytest.raises(LayoutError, match=r"field 'n_visits' \(offset, size\) \(\d+, \d+\) in "
                                          r"C, None in Python$"):
        check_layout(_planted(Loop, Loop._fields_[:-1]), layout)
    padded = Stop._fields_ + [("extra", ctypes.c_int)]
    with pytest.raises(LayoutError, match=r"field 'extra' \(offset, size\) None in C"):
        check_layout(_planted(Stop, padded), layout)
    with pytest.raises(LayoutError, match=r"only in C: \['Visit'\], only in Python: \[\]"):
        check_layout({k: v for k, v in RECORDS.items() if k != "Visit"}, layout)
    assert issubclass(LayoutError, ImportError)


def test_the_codes_are_the_extensions_constants():
    names = [f"{p}_{n}" for p, ns in (
        ("OP", ("READ", "WRITE", "ADVANCE")), ("ENTRY", ("COPY", "PEEK", "SHIFT", "GET")),
        ("SCHEME", ("SEQUENCED", "GAUSS_SEIDEL")),
        ("STOP", ("DONE", "FULL", "INTERRUPTED", "CALL", "STEP", "RULE", "NONFINITE",
                  "CHECK_READ", "RAISED", "TERMINATED"))) for n in ns]
    codes = {n: getattr(compiled._loop, n) for n in names}
    assert all(isinstance(c, int) for c in codes.values())
    for prefix in ("OP_", "ENTRY_", "SCHEME_", "STOP_"):
        group = [c for n, c in codes.items() if n.startswith(prefix)]
        assert sorted(group) == list(range(len(group)))
    assert not any(hasattr(compiled, n) for n in names)  # no second definition in Python


def _run(loop: Loop):
    stop = Stop()
    return compiled._loop.run(ctypes.addressof(loop), 0, np.zeros((4, 1)),
                              ctypes.addressof(stop)), stop


def test_a_program_out_of_range_is_refused_before_any_call():
    sigint, fatal = ctypes.c_int(0), (ctypes.c_int * 1)()
    comps = program.array(program.Component, [program.Component(N=1)])
    ops = program.array(Op, [Op(kind=compiled._loop.OP_READ, owner=1, line=-1)])
    loop = Loop(compiled._loop.SCHEME_SEQUENCED, 0.0, 0.1, 3, ctypes.addressof(sigint),
                ctypes.addressof(fatal), ctypes.addressof(comps), ctypes.addressof(ops),
                n_components=1, n_ops=1)
    with pytest.raises(ValueError, match="op 0 is out of range"):
        _run(loop)
    loop.n_ops = 0
    comps[0].N = 0
    with pytest.raises(ValueError, match="component 0: a step multiple is < 1"):
        _run(loop)
    comps[0].N = 1
    loop.scheme = 7
    with pytest.raises(ValueError, match="unknown scheme"):
        _run(loop)
    loop.scheme = compiled._loop.SCHEME_SEQUENCED
    loop.n_components = 0  # nothing to step, record or call: rows of time only
    exception, stop = _run(loop)
    assert exception is None
    assert (stop.code, stop.k, stop.rows) == (compiled._loop.STOP_DONE, 3, 4)


def test_the_import_of_the_compiled_loop_checks_the_layout(monkeypatch):
    swapped = list(Op._fields_)
    swapped[0], swapped[1] = swapped[1], swapped[0]  # kind and owner
    monkeypatch.setattr(program, "RECORDS", _planted(Op, swapped))
    try:
        with pytest.raises(LayoutError, match="record Op differs from _loop.h: field 'kind'"):
            importlib.reload(compiled)
    finally:
        monkeypatch.undo()
        importlib.reload(compiled)
