"""Native FMI hosts for the tests: fmusim (the Reference FMUs' simulator) and the driver of
hostile calls ``tests/hosts/fmi_edge.c``, each run in a child process; their results against
FMPy's.

fmusim prints every value with 16 significant digits (``%.16g``): :func:`fmpy_rows` formats
FMPy's results the same way, so that two runs compare as text, digit for digit.
"""

from __future__ import annotations

import csv
import os
import shutil
import subprocess
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np
from engines import libpython
from fmu_instance import fmi_start_values

HOSTS = Path(__file__).resolve().with_name("hosts")
TIMEOUT = 120  # s
#: the FMI 2.0 functions of a co-simulation FMU (the common ones and those of co-simulation):
#: what every native FMU exports
FMI2_CO_SIMULATION = {
    "fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2SetDebugLogging", "fmi2Instantiate",
    "fmi2FreeInstance", "fmi2SetupExperiment", "fmi2EnterInitializationMode",
    "fmi2ExitInitializationMode", "fmi2Terminate", "fmi2Reset", "fmi2GetReal", "fmi2GetInteger",
    "fmi2GetBoolean", "fmi2GetString", "fmi2SetReal", "fmi2SetInteger", "fmi2SetBoolean",
    "fmi2SetString", "fmi2GetFMUstate", "fmi2SetFMUstate", "fmi2FreeFMUstate",
    "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate", "fmi2DeSerializeFMUstate",
    "fmi2GetDirectionalDerivative", "fmi2SetRealInputDerivatives",
    "fmi2GetRealOutputDerivatives", "fmi2DoStep", "fmi2CancelStep", "fmi2GetStatus",
    "fmi2GetRealStatus", "fmi2GetIntegerStatus", "fmi2GetBooleanStatus", "fmi2GetStringStatus"}
#: a user's build of a native FMU's <SourceFiles> into a shared library with the system gcc
#: (the flags of the shipped binaries, fmukit.platforms.CFLAGS, for this host)
GCC_FLAGS = ("-shared", "-fPIC", "-O2", "-std=c99", "-ffp-contract=off", "-fvisibility=hidden")


def gcc_shared_object(sources_dir: Path, dest: Path, files: Iterable[str],
                      *flags: str) -> Path:
    """``gcc GCC_FLAGS flags -I<FMI 2 headers> -o dest files -lm`` run in ``sources_dir``."""
    from fmukit.source_fmu import fmi2_headers

    gcc = shutil.which("gcc")
    assert gcc is not None, "gcc is not installed (apt-get install gcc)"
    subprocess.run([gcc, *GCC_FLAGS, *flags, "-I", str(fmi2_headers()), "-o", str(dest),
                    *files, "-lm"], cwd=sources_dir, check=True, capture_output=True, text=True)
    return Path(dest)


def build_fmusim(script: Path, out: Path) -> Path:
    """fmusim built by ``script`` (tests/hosts/fmusim/build.sh) into ``out``."""
    proc = subprocess.run(["bash", str(script), str(out)], capture_output=True, text=True,
                          timeout=900, check=True)
    return Path(proc.stdout.strip().splitlines()[-1])


def build_edge_driver(out: Path, headers: Path) -> Path:
    """``fmi_edge`` compiled warning-free (C99, -Wall -Wextra -pedantic -Werror) into ``out``."""
    cc = shutil.which("gcc") or shutil.which("cc")
    binary = out / "fmi_edge"
    subprocess.run([cc, "-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-I",
                    str(headers), "-o", str(binary), str(HOSTS / "fmi_edge.c"), "-ldl"],
                   check=True, capture_output=True, text=True)
    return binary


#: component of the scenario modified_straight_native -> the prefix of its macros in
#: hil_variables.h (closed_loop.h)
COMPONENTS = {"plant": "PLANT", "controller": "CONTROLLER"}


def variables_header(fmus: Mapping[str, Path]) -> str:
    """hil_variables.h: the GUID, value references and Enumeration item values
    (``<MACRO>_<VARIABLE>_<ITEM>``) of each component's FMU."""
    from fmpy import read_model_description

    lines = ["/* hil_variables.h: written by tests/hosts.py from the FMUs' XML */"]
    for component, macro in COMPONENTS.items():
        md = read_model_description(str(fmus[component]))
        lines.append(f'#define {macro}_GUID "{md.guid}"')
        lines += [f"#define {macro}_VR_{v.name.upper()} {v.valueReference}u"
                  for v in md.modelVariables]
        lines += [f"#define {macro}_{v.name.upper()}_{item.name.upper()} {item.value}"
                  for v in md.modelVariables if v.type == "Enumeration"
                  for item in v.declaredType.items]
    return "\n".join(lines) + "\n"


def host_env(python: bool) -> dict[str, str]:
    """The environment of a native host: libpython preloaded for Python-based FMUs, and no
    preload at all otherwise."""
    env = {k: v for k, v in os.environ.items() if k != "LD_PRELOAD"}
    if python:
        env["LD_PRELOAD"] = str(libpython())
    return env


def run_fmusim(fmusim: Path, fmu: Path, out: Path, *, stop: float, interval: float,
               start: Mapping[str, object] = {}, input_file: Path | None = None,
               python: bool = False) -> subprocess.CompletedProcess:
    """``fmusim`` in co-simulation from 0 to ``stop``, writing ``out`` (CSV); an Enumeration's
    start value may be given by its item name (fmusim gets the value)."""
    args = [str(fmusim), "--interface-type", "cs", "--stop-time", repr(stop),
            "--output-interval", repr(interval), "--output-file", str(out)]
    for name, value in fmi_start_values(fmu, start).items():
        args += ["--start-value", name, str(value)]
    if input_file is not None:
        args += ["--input-file", str(input_file)]
    return subprocess.run([*args, str(fmu)], capture_output=True, text=True, timeout=TIMEOUT,
                          cwd=out.parent, env=host_env(python), check=False)


def read_csv(path: Path) -> list[list[str]]:
    """The rows of a CSV file (the header first), as text."""
    with path.open(newline="") as fh:
        return list(csv.reader(fh))


def fmpy_rows(result: np.ndarray) -> list[list[str]]:
    """An FMPy result as fmusim writes it: the header, then ``%.16g`` (Booleans 0/1)."""
    names = result.dtype.names
    return [list(names)] + [[str(int(v)) if isinstance(v, np.bool_) else f"{float(v):.16g}"
                             for v in row] for row in result]


def write_input(path: Path, time: np.ndarray, signals: Mapping[str, np.ndarray]) -> Path:
    """An fmusim input file: ``time`` and the input columns."""
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["time", *signals])
        for k, t in enumerate(time):
            writer.writerow([repr(float(t)), *(repr(float(s[k])) for s in signals.values())])
    return path


def fmpy_input(time: np.ndarray, signals: Mapping[str, np.ndarray]) -> np.ndarray:
    """The same signals as an FMPy input (structured array)."""
    names: Iterable[str] = ["time", *signals]
    return np.array(list(zip(time, *signals.values())), dtype=[(n, float) for n in names])


def run_edge(driver: Path, case: str, unzipdir: Path, model: str,
             python: bool = False) -> tuple[int, dict[str, int], str]:
    """(exit status, {key: value} printed, stderr) of ``fmi_edge CASE`` on an unpacked FMU."""
    proc = subprocess.run([str(driver), case, str(unzipdir), model],
                          capture_output=True, text=True, timeout=TIMEOUT, env=host_env(python),
                          check=False)
    values = dict(line.split() for line in proc.stdout.splitlines() if line.strip())
    return proc.returncode, {k: int(v) for k, v in values.items()}, proc.stderr
