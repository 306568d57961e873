"""Bare loops making the master's FMI calls (bench_cosim.py): with FMPy's FMU2Slave methods,
with the master's own Batch objects, and in C (benchmarks/bare_loop.c)."""

from __future__ import annotations

import ctypes
import subprocess
import time
from pathlib import Path

import numpy as np
from _common import ROOT
from _cosim_timing import planned

from cosim.engine.exchange import Read
from cosim.engine.instance import element


def run_bare_fmpy(scenario) -> float:
    """Wall s of the master's FMI call sequence made with FMU2Slave methods (docstring)."""
    exp = scenario.experiment
    h, n, t0 = exp.step, exp.n_steps, exp.start
    with planned(scenario) as (inst, p):
        tables = {id(t): [0.0] * len(t) for t in p.tables}
        calls = []
        for item in p.sequence:
            i = inst[item.component]
            vrs = [i.vars[v].value_reference for v in item.batch.names]
            if isinstance(item, Read):
                boolean = i.vars[item.batch.names[0]].type == "Boolean"
                get = i.fmu.getBoolean if boolean else i.fmu.getReal
                calls.append((False, get, vrs, tables[id(item.table)], item.start, None))
            else:
                calls.append((True, i.fmu.setReal, vrs, tables[id(item.source)], 0, item.pairs))
        steppers = [(i.fmu.doStep, i.fmu.getBoolean if i.stop_variables else None,
                     [i.vars[v].value_reference for v in i.stop_variables])
                    for i in inst.values()]
        start_time = time.perf_counter()
        for k in range(n + 1):
            for is_set, call, vrs, table, start, pairs in calls:
                if is_set:
                    values = [0.0] * len(vrs)
                    for i, s in pairs:
                        values[i] = table[s]
                    call(vrs, values)
                else:
                    table[start:start + len(vrs)] = call(vrs)
            if k < n:
                t = t0 + k * h
                for do_step, stop_rule, stop_vrs in steppers:
                    do_step(currentCommunicationPoint=t, communicationStepSize=h)
                    if stop_rule is not None:
                        stop_rule(stop_vrs)
        return time.perf_counter() - start_time


def run_bare_ctypes(scenario) -> float:
    """Wall s of the same calls through the master's own Batch objects, nothing else."""
    exp = scenario.experiment
    h, n, t0 = exp.step, exp.n_steps, exp.start
    with planned(scenario) as (inst, p):
        calls = []
        for item in p.sequence:
            if isinstance(item, Read):
                calls.append((item.batch.read, None, None, None))
            else:
                calls.append((item.batch.write, item.batch.values, item.source, item.pairs))
        steppers = [(i.do_step, i.stop_rule) for i in inst.values()]
        start_time = time.perf_counter()
        for k in range(n + 1):
            for call, dst, src, pairs in calls:
                if pairs is not None:
                    for i, s in pairs:
                        dst[i] = src[s]
                call()
            if k < n:
                t = t0 + k * h
                for do_step, stop_rule in steppers:
                    do_step(t, h)
                    stop_rule()
        return time.perf_counter() - start_time


class _Batch(ctypes.Structure):
    _fields_ = [("get", ctypes.c_void_p), ("set", ctypes.c_void_p), ("component", ctypes.c_void_p),
                ("vrs", ctypes.c_void_p), ("n", ctypes.c_size_t), ("values", ctypes.c_void_p),
                ("n_pairs", ctypes.c_size_t), ("dst", ctypes.c_void_p),
                ("src", ctypes.c_void_p)]


class _Stepper(ctypes.Structure):
    _fields_ = [("do_step", ctypes.c_void_p), ("component", ctypes.c_void_p),
                ("get_fallen", ctypes.c_void_p), ("fallen_vr", ctypes.c_void_p),
                ("fallen", ctypes.c_void_p)]


def bare_library(work: Path) -> ctypes.CDLL:
    """benchmarks/bare_loop.c built with gcc into ``work``."""
    lib = work / "bare_loop.so"
    subprocess.run(["gcc", "-O2", "-std=c99", "-shared", "-fPIC", "-ffp-contract=off",
                    "-Wall", "-Wextra", "-pedantic", "-o", str(lib),
                    str(ROOT / "benchmarks" / "bare_loop.c")], check=True)
    bare = ctypes.CDLL(str(lib))
    bare.bare_loop.restype = ctypes.c_long
    bare.bare_loop.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p,
                               ctypes.c_size_t, ctypes.c_void_p, ctypes.c_size_t,
                               ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_long]
    return bare


def run_bare_c(scenario, bare: ctypes.CDLL) -> float:
    """Wall s of bare_loop.c making the master's FMI calls (Real batches) on instances set up
    as the master sets them up, recording the scenario's outputs."""
    exp = scenario.experiment
    with planned(scenario) as (inst, p):
        keep: list = []
        batches = (_Batch * len(p.sequence))()
        for b, item in zip(batches, p.sequence):
            read = isinstance(item, Read)
            call = item.batch.call(write=not read)
            if read:
                b.get = call.function
            else:
                b.set = call.function
            b.component, b.vrs, b.n, b.values = call.component, call.vrs, call.n, call.values
            if not read:
                dst = (ctypes.c_size_t * len(item.pairs))(*(i for i, _ in item.pairs))
                src = (ctypes.c_void_p * len(item.pairs))(
                    *(element(item.source, s) for _, s in item.pairs))
                keep += [dst, src]
                b.n_pairs, b.dst, b.src = len(item.pairs), ctypes.addressof(dst), \
                    ctypes.addressof(src)
        steppers = (_Stepper * len(inst))()
        for x, i in zip(steppers, inst.values()):
            stop = i.stop_call  # bare_loop.c reads one stop variable, as the shipped rule
            x.do_step, x.component = i.do_step_address, i.component.value
            if stop is not None:
                assert stop.n == 1, "bare_loop.c reads one stop variable per component"
                x.get_fallen, x.fallen_vr, x.fallen = stop.function, stop.vrs, stop.values
        slots = [(t, s) for t in p.tables for s in range(len(t))]
        recorded = (ctypes.c_void_p * len(p.columns))(
            *(element(*slots[r - 1]) for r in p.columns))
        rows = np.zeros((exp.n_steps + 1, 1 + len(p.columns)))
        t0 = time.perf_counter()
        done = bare.bare_loop(batches, len(batches), steppers, len(steppers), recorded,
                              len(p.columns), rows.ctypes.data, exp.start, exp.step,
                              exp.n_steps)
        wall = time.perf_counter() - t0
        if done != exp.n_steps + 1:
            raise RuntimeError(f"bare C loop stopped at point {done}")
        return wall
