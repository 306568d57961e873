"""Both native FMUs linked into one static program (a HIL target image, tests/hosts/hil_image.c):
each FMU's <SourceFiles> compiled with the standard FMI 2.0 headers and FMI2_FUNCTION_PREFIX
(its model identifier), so that every external name of its code carries the prefix; the image
runs the closed loop of the shipped scenario modified_straight_native and its rows equal
bikefmu's, bit for bit.  The shared libraries of the same sources export the FMI functions
only, and the sources hold no global mutable state."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import require_tool
from fmpy import extract, read_model_description
from hosts import FMI2_CO_SIMULATION, variables_header

from cosim import load_scenario, shipped_scenarios, simulate
from fmu_controller.build_native import build_native_controller_fmu
from fmu_plant.fmu.build_native import build_native_plant_fmu

#: C compilers and two FMU builds: some minutes
pytestmark = [pytest.mark.compiler, pytest.mark.slow, pytest.mark.native_host]

HOSTS = Path(__file__).resolve().parent / "hosts"
#: the standard FMI 2.0 headers (those of the Reference FMUs, which honour FMI2_FUNCTION_PREFIX)
STANDARD_HEADERS = HOSTS / "fmusim" / "include"
#: the flags of the native FMUs' shared libraries (fmukit.source_fmu.CFLAGS) for an object file
OBJECT_FLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-c")
WARNINGS = ("-Wall", "-Wextra", "-pedantic", "-Werror")


@pytest.fixture(scope="module")
def native_fmus(tmp_path_factory) -> dict[str, Path]:
    """Scenario component -> its native FMU, built into a fresh folder."""
    out = tmp_path_factory.mktemp("native_fmus")
    return {"plant": build_native_plant_fmu(out / "plant"),
            "controller": build_native_controller_fmu(out / "controller")}


def _nm(*args: str) -> list[tuple[str, str]]:
    """(type letter, name) of the symbols ``nm args`` lists."""
    nm = require_tool("nm", "apt-get install binutils")
    out = subprocess.run([nm, *args], capture_output=True, text=True, check=True).stdout
    return [(parts[-2], parts[-1]) for parts in map(str.split, out.splitlines())
            if len(parts) >= 2 and not parts[-1].endswith(":")]


def _objects(fmu: Path, out: Path) -> tuple[str, list[Path]]:
    """(model identifier, object files) of the FMU's <SourceFiles>, each compiled with
    FMI2_FUNCTION_PREFIX = model identifier + "_" and the standard headers into ``out``;
    without position independence, so that constant tables are read-only data (nm R, r) and
    only writable objects are data or bss (with -fPIC tables of pointers are data, relro)."""
    gcc = require_tool("gcc", "apt-get install gcc")
    md = read_model_description(str(fmu))
    identifier = md.coSimulation.modelIdentifier
    sources = Path(extract(str(fmu), unzipdir=str(out / identifier))) / "sources"
    (config,) = md.buildConfigurations
    objects = []
    for name in [f for file_set in config.sourceFileSets for f in file_set.sourceFiles]:
        obj = out / f"{identifier}_{Path(name).stem}.o"
        subprocess.run([gcc, *OBJECT_FLAGS, *WARNINGS, "-fno-pic",
                        f"-DFMI2_FUNCTION_PREFIX={identifier}_", "-I", str(STANDARD_HEADERS),
                        "-o", str(obj), name], cwd=sources, check=True)
        objects.append(obj)
    return identifier, objects


@pytest.fixture(scope="module")
def prefixed_objects(native_fmus, tmp_path_factory) -> dict[str, list[Path]]:
    """Model identifier -> the object files of its FMU (:func:`_objects`)."""
    out = tmp_path_factory.mktemp("objects")
    return dict(_objects(fmu, out) for fmu in native_fmus.values())


def test_every_external_name_is_prefixed(prefixed_objects):
    for identifier, objects in prefixed_objects.items():
        defined = _nm("--defined-only", "--extern-only", *map(str, objects))
        assert defined and [n for _, n in defined if not n.startswith(f"{identifier}_")] == []
        assert {f"{identifier}_{f}" for f in FMI2_CO_SIMULATION} <= {n for _, n in defined}


def test_no_global_mutable_state(prefixed_objects):
    """No object, static or external, in a writable section (data, bss, common)."""
    for objects in prefixed_objects.values():
        symbols = _nm("--defined-only", *map(str, objects))
        assert any(kind in "Rr" for kind, _ in symbols)  # the model and its tables
        assert [(k, n) for k, n in symbols if k in "bBcCdDgGsS"] == []


def test_shared_libraries_export_only_the_fmi_functions(native_fmus, tmp_path):
    """The binaries built with -fvisibility=hidden export the FMI functions, unprefixed."""
    from fmpy import platform, sharedLibraryExtension

    for fmu in native_fmus.values():
        identifier = read_model_description(str(fmu)).coSimulation.modelIdentifier
        unzipped = Path(extract(str(fmu), unzipdir=str(tmp_path / identifier)))
        library = unzipped / "binaries" / platform / f"{identifier}{sharedLibraryExtension}"
        exported = _nm("-D", "--defined-only", str(library))
        assert {name for _, name in exported} == FMI2_CO_SIMULATION


@pytest.mark.parametrize("compiler", ["gcc", "clang"])
def test_hil_image_compiles_without_warnings(native_fmus, tmp_path, compiler):
    cc = require_tool(compiler, f"apt-get install {compiler}")
    (tmp_path / "hil_variables.h").write_text(variables_header(native_fmus))
    for source in ("hil_image.c", "closed_loop.c"):
        proc = subprocess.run([cc, *OBJECT_FLAGS, *WARNINGS, "-I", str(STANDARD_HEADERS), "-I",
                               str(tmp_path), "-o", str(tmp_path / f"{source}.o"),
                               str(HOSTS / source)], capture_output=True, text=True,
                              check=False)
        assert proc.returncode == 0 and proc.stderr == "", (source, proc.stderr)


def test_hil_image_runs_the_closed_loop_bit_identical(native_fmus, prefixed_objects, tmp_path,
                                                     project_fmu_cache):
    gcc = require_tool("gcc", "apt-get install gcc")
    objects = [obj for objs in prefixed_objects.values() for obj in objs]
    (tmp_path / "hil_variables.h").write_text(variables_header(native_fmus))
    image = tmp_path / "hil_image"
    subprocess.run([gcc, *OBJECT_FLAGS[:-1], *WARNINGS, "-static", "-I", str(STANDARD_HEADERS),
                    "-I", str(tmp_path), "-o", str(image), str(HOSTS / "hil_image.c"),
                    str(HOSTS / "closed_loop.c"), *map(str, objects), "-lm"], check=True)
    # static: no symbol left for a loader
    assert [name for kind, name in _nm("--undefined-only", str(image)) if kind == "U"] == []
    proc = subprocess.run([str(image)], capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    header, *lines = proc.stdout.splitlines()
    rows = np.array([[float.fromhex(v) for v in line.split()] for line in lines])

    scenario = load_scenario(shipped_scenarios()["modified_straight_native"].path)
    result = simulate(scenario, loop="compiled")
    assert result.status == "ok", result.reason
    assert header.split() == ["time", *scenario.outputs.variables]
    expected = np.column_stack([result.data[name] for name in result.data.dtype.names])
    assert rows.shape == expected.shape == (scenario.experiment.n_steps + 1, len(header.split()))
    assert np.array_equal(rows, expected)
    assert np.ptp(result.data["plant.theta"]) > 1e-3  # the loop does something
