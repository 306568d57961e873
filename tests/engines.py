"""Run an exported system in a third-party engine, in a subprocess, and return its time series.

Engines can segfault (libcosim on a failed instantiate, ecos on runs shorter than 10 steps), so
``run_engine`` runs this file as a script in a child process with a timeout; the child writes
the samples to an ``.npz`` file: ``time`` (s) and one float64 array per ``"component.variable"``.

Engines:

* ``libcosim``: libcosimpy on an ``.ssp`` or an ``OspSystemStructure.xml``; the step is the
  system's own (``osp:FixedStepAlgorithm`` / ``BaseStepSize``).  Times are integer
  nanoseconds.  libcosimpy's ``time_series_real_samples`` trims as many samples from the end
  as there are step numbers equal to 0, which drops the last sample when reading from step 0,
  so the samples are read with libcosimc's ``cosim_observer_slave_get_real_samples`` directly.
* ``ecospy``: ecos through its Python API (``EcosSimulation``), parameter set by name.
* ``ecos-cli``: the ``ecos simulate`` binary of the ecospy wheel (copied with its run bit set if
  the wheel lacks it), with libpython preloaded (``LD_PRELOAD``) so that it can load Python
  FMUs, ``--parameterSet NAME``.  Its CSV has 6 decimals and one row per step start (t = 0 to
  stop - h, no row at stop).  It must exit with status 0 (the FMUs' export library does not
  finalize the interpreter at exit, as pythonfmu's own did, which crashed ecos there).

Every engine runs with ``TMPDIR`` in the work directory: the FMUs they unpack (and leave
behind when they crash) stay there.

libcosim occasionally aborts with glibc's "corrupted double-linked list" (about 3 of 300 runs
of the Python FMUs here, only under load, never reproduced in isolation); a child killed by a
signal is run once more with an :class:`EngineCrashWarning`, shown in pytest's summary.  Wrong
numbers or a second crash still fail.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import stat
import subprocess
import sys
import sysconfig
import warnings
from itertools import pairwise
from pathlib import Path

import numpy as np

TIMEOUT = 300  # s
#: the ecos CLI prints 6 decimals
CSV_ATOL = 5e-7 + 1e-12
#: libcosim (rad): it passes each step as t(k+1) - t(k) of its double times from integer
#: nanoseconds (``libcosim_steps``), which differs from h by an ulp at most steps; the plant's
#: RK4 then differs in the last bits, and the 200 steps of the closed loop spread that to tens
#: of ulps (1.6e-15 rad measured on a steer of 0.45 rad).  That the step alone makes the
#: difference is tested bit for bit (tests/test_native_plant_hosts.py).
LIBCOSIM_ATOL = 1e-13


def libcosim_steps(stop: float, step: float) -> list[tuple[float, float]]:
    """[(t_k, h_k)] as libcosim passes them to doStep from t = 0: its times, integer
    nanoseconds made doubles, and h_k = t_(k+1) - t_k."""
    ns = round(step * 1e9)
    times = [k * ns / 1e9 for k in range(round(stop / step) + 1)]
    return [(t0, t1 - t0) for t0, t1 in pairwise(times)]


class EngineError(RuntimeError):
    """The engine failed, crashed or timed out (the message has its exit status and stderr)."""


def libpython() -> Path:
    """The shared libpython of this interpreter (to preload into native hosts)."""
    return Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("INSTSONAME")


def ecos_binary(work: Path) -> Path:
    """The ecos CLI of the ecospy wheel, copied into ``work`` with its run bit if it lacks it."""
    import ecospy
    binary = Path(ecospy.__file__).parent / "binaries" / "ecos"
    if os.access(binary, os.X_OK):
        return binary
    copy = work / "ecos"
    shutil.copy2(binary, copy)
    copy.chmod(copy.stat().st_mode | stat.S_IXUSR)
    return copy


class EngineCrashWarning(UserWarning):
    """An engine process was killed by a signal and the run was repeated."""


def _run(label: str, args: list[str], work: Path, timeout: float,
         **env: str) -> subprocess.CompletedProcess:
    """Run ``args`` in ``work`` with ``TMPDIR=work/tmp`` (and ``env``); EngineError on timeout."""
    tmp = work / "tmp"
    tmp.mkdir(exist_ok=True)
    try:
        return subprocess.run(args, capture_output=True, text=True, timeout=timeout, cwd=work,
                              env=dict(os.environ, TMPDIR=str(tmp), **env), check=False)
    except subprocess.TimeoutExpired:
        raise EngineError(f"{label}: no result after {timeout} s") from None


def run_engine(engine: str, system: Path, variables: list[str], work: Path, *, stop: float,
               step: float, parameter_set: str | None = None,
               timeout: float = TIMEOUT) -> dict[str, np.ndarray]:
    """Run ``system`` to ``stop`` in ``engine``; {"time": ..., variable: ...} from the child.

    libcosim samples a component at its own steps: read components of one step size together
    (``time`` is that of the last variable).
    """
    work, system = Path(work).resolve(), Path(system).resolve()  # the engines run in ``work``
    work.mkdir(parents=True, exist_ok=True)
    if engine == "ecos-cli":
        return _ecos_cli(system, variables, work, stop, step, parameter_set, timeout)
    out = work / f"{engine}.npz"
    args = [sys.executable, "-X", "faulthandler", __file__, engine, str(system), str(out),
            json.dumps(variables), repr(stop), repr(step), parameter_set or ""]
    proc = _run(engine, args, work, timeout)
    if proc.returncode < 0:  # killed by a signal: once more, and say so (module docstring)
        warnings.warn(f"{engine} crashed (signal {-proc.returncode}): "
                      f"{proc.stderr.strip()[-300:]}; repeating the run", EngineCrashWarning,
                      stacklevel=2)
        out.unlink(missing_ok=True)
        proc = _run(engine, args, work, timeout)
    if proc.returncode != 0 or not out.exists():
        when = "after" if out.exists() else "before"
        raise EngineError(f"{engine} exited with status {proc.returncode} {when} writing its "
                          f"results: {proc.stderr.strip()[-3000:]}")
    with np.load(out) as data:
        return {k: data[k] for k in data.files}


def _ecos_cli(system: Path, variables: list[str], work: Path, stop: float, step: float,
              parameter_set: str | None, timeout: float) -> dict[str, np.ndarray]:
    args = [str(ecos_binary(work)), "simulate", "--path", str(system), "--stopTime", repr(stop),
            "--stepSize", repr(step), "--noParallel"]
    if parameter_set is not None:
        args += ["--parameterSet", parameter_set]
    if not libpython().is_file():
        raise EngineError(f"no shared libpython at {libpython()} to preload into ecos")
    for old in work.glob("*.csv"):
        old.unlink()
    proc = _run("ecos", args, work, timeout, LD_PRELOAD=str(libpython()))
    csvs = sorted(work.glob("*.csv"))
    written = "Wrote CSV data to file" in proc.stdout + proc.stderr
    if proc.returncode != 0 or not (csvs and written):
        raise EngineError(f"ecos exited with status {proc.returncode}: "
                          f"{(proc.stdout + proc.stderr).strip()[-2000:]}")
    return read_ecos_csv(csvs[-1], variables)


def read_ecos_csv(path: Path, variables: list[str]) -> dict[str, np.ndarray]:
    """The ecos CLI's CSV: ``iterations, time``, then ``component::variable[TYPE]`` columns."""
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh, skipinitialspace=True))
    header = rows[0]
    table = {name: [row[i] for row in rows[1:]] for i, name in enumerate(header)}
    out = {"time": np.array(table["time"], dtype=float)}
    for var in variables:
        column = var.replace(".", "::", 1) + "[REAL]"
        if column not in table:
            raise EngineError(f"{path}: no column {column!r}")
        out[var] = np.array(table[column], dtype=float)
    return out


# --- child side ------------------------------------------------------------------------------

def _libcosim(system: Path, variables: list[str], stop: float, step: float) -> dict[str, np.ndarray]:
    from ctypes import POINTER, c_double, c_int, c_int64, c_size_t, c_uint32

    from libcosimpy._internal import get_last_error_message, libcosimc, wrap_function
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.WARNING)
    try:
        if system.suffix == ".xml":
            execution = CosimExecution.from_osp_config_file(str(system))
        else:
            execution = CosimExecution.from_ssp_file(str(system))
    except AssertionError:  # libcosimpy asserts on a null execution
        raise RuntimeError(f"{system}: {get_last_error_message()}") from None
    observer = CosimObserver.create_time_series()
    execution.add_observer(observer)
    refs = []
    for var in variables:
        comp, name = var.split(".", 1)
        index = execution.slave_index_from_instance_name(comp)
        vr = {v.name.decode(): v.reference for v in execution.slave_variables(index)}[name]
        observer.start_time_series(index, vr, CosimVariableType.REAL)
        refs.append((index, vr))
    stop_ns = round(stop * 1e9)
    if not execution.simulate_until(stop_ns):
        raise RuntimeError(f"simulate_until failed: {get_last_error_message()}")
    n = round(stop / step) + 2  # room for one more sample than expected
    get = wrap_function(lib=libcosimc(), funcname="cosim_observer_slave_get_real_samples",
                        restype=c_int64,
                        argtypes=[POINTER(CosimObserver), c_int, c_uint32, c_int64, c_size_t,
                                  c_double * n, c_int64 * n, c_int64 * n])
    out = {}
    for var, (index, vr) in zip(variables, refs):
        values, steps, times = (c_double * n)(), (c_int64 * n)(), (c_int64 * n)()
        got = get(observer._CosimObserver__ptr, index, vr, 0, n, values, steps, times)
        if got < 0:
            raise RuntimeError(f"cannot read the samples of {var}")
        out["time"] = np.array(times[:got], dtype=float) * 1e-9
        out["step_number"] = np.array(steps[:got], dtype=float)
        out[var] = np.array(values[:got])
    return out


def _ecospy(system: Path, variables: list[str], stop: float, step: float,
            parameter_set: str | None) -> dict[str, np.ndarray]:
    from ecospy import EcosSimulation

    sim = EcosSimulation(step_size=step, ssp_path=str(system))
    if not sim.init(0.0, parameter_set):
        from ecospy import EcosLib
        raise RuntimeError(f"init failed: {EcosLib.get_last_error()}")
    ids = [v.replace(".", "::", 1) for v in variables]
    n = round(stop / step)
    rows = []
    for k in range(n + 1):
        rows.append([sim.get_time(), *(sim.get_real(i) for i in ids)])
        if k < n:
            sim.step()
    sim.terminate()
    sim.free()
    data = np.array(rows)
    return {"time": data[:, 0], **{v: data[:, i + 1] for i, v in enumerate(variables)}}


def _child(argv: list[str]) -> None:
    parser = argparse.ArgumentParser()
    for name in ("engine", "system", "out", "variables", "stop", "step", "parameter_set"):
        parser.add_argument(name)
    a = parser.parse_args(argv)
    variables = json.loads(a.variables)
    system, stop, step = Path(a.system), float(a.stop), float(a.step)
    if a.engine == "libcosim":
        data = _libcosim(system, variables, stop, step)
    else:
        data = _ecospy(system, variables, stop, step, a.parameter_set or None)
    np.savez(a.out, **data)


if __name__ == "__main__":
    _child(sys.argv[1:])
