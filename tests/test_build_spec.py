"""Every FMU's build reads only the inputs of its build spec (fmukit.spec.FmuSpec).

Each FMU is built from its spec while recording what the build reads:

* every file Python opens (``sys.addaudithook``, event ``open``);
* the code of every Python function that runs (``sys.setprofile``): the build-time modules;
* every header gcc reads (its make rules, ``SUNPRO_DEPENDENCIES``: ``-MD -MF`` for every
  compiled file), the staged names mapped back to the spec's C files.

Files under the repository root must be among the spec's inputs (``input_files``), staged C
files among its ``c_files`` or generated files.  The self-tests drop one input from a spec: the
build then fails or reads a file outside the spec.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import sys
from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path
from typing import NamedTuple

import pytest

from cosim import project
from fmu_controller import build as controller_build
from fmu_controller import build_native as controller_native
from fmu_plant.fmu import build as plant_build
from fmu_plant.fmu import build_native as plant_native
from fmukit import NativeBuildError, build_python_fmu, write_source_fmu
from fmukit.spec import FMUKIT, FmuSpec

pytestmark = [pytest.mark.slow, pytest.mark.compiler]  # builds every FMU, recording what it reads

ROOT = Path(__file__).resolve().parents[1]
THIS = Path(__file__).resolve()

#: FMU name -> its spec factory, as its builder makes it
SPECS: dict[str, Callable[[], FmuSpec]] = {
    project.PLANT: plant_build.plant_spec,
    project.CONTROLLER: lambda: controller_build.SPEC,
    project.NATIVE_CONTROLLER: lambda: controller_native.SPEC,
    project.NATIVE_PLANT: plant_native.native_plant_spec,
}

#: the open paths of the recording in progress (audit hooks cannot be removed: the hook adds
#: to the last set of this list, and records nothing while it is empty)
_OPENED: list[set[str]] = []


def _audit(event: str, args: tuple) -> None:
    if event == "open" and _OPENED and isinstance(args[0], str | bytes | os.PathLike):
        _OPENED[-1].add(os.path.abspath(os.fsdecode(args[0])))


sys.addaudithook(_audit)


@contextmanager
def _recording():
    """The files opened and the code files run inside the block: ({path}, {path})."""
    opened: set[str] = set()
    code: set[str] = set()

    def profile(frame, event, arg):
        if event == "call":
            code.add(frame.f_code.co_filename)

    _OPENED.append(opened)
    sys.setprofile(profile)
    try:
        yield opened, code
    finally:
        sys.setprofile(None)
        _OPENED.pop()


def _in_repository(paths) -> set[Path]:
    out = set()
    for path in paths:
        resolved = Path(path).resolve()
        if resolved.is_relative_to(ROOT) and resolved != THIS and resolved.is_file():
            out.add(resolved)
    return out


def _headers(rules: Path, spec: FmuSpec) -> set[Path | str]:
    """The repository files behind the headers gcc read (make rules, one per compiled file):
    staged names mapped to the spec's C files, generated files left out, a staged name the
    spec lacks as ``"sources/<name>"``, absolute paths under the repository root as they are."""
    found: set[Path | str] = set()
    if not rules.is_file():
        return found
    for rule in rules.read_text().replace("\\\n", " ").splitlines():
        for dep in rule.partition(":")[2].split():
            path = Path(dep)
            if path.is_absolute():
                found |= _in_repository([path])
            elif dep in spec.c_files:
                found.add(Path(spec.c_files[dep]).resolve())
            elif dep not in spec.generated:
                found.add(f"sources/{dep}")
    return found


class Audit(NamedTuple):
    #: the spec the build got
    spec: FmuSpec
    #: the repository files the build read (and "sources/<name>" for staged files not in it)
    read: set
    #: the build's exception, or None
    error: Exception | None

    @property
    def outside(self) -> set:
        """What the build read beyond the spec's inputs."""
        return self.read - set(self.spec.input_files())

    @property
    def within_spec(self) -> bool:
        return self.error is None and not self.outside


def audit(make_spec: Callable[[], FmuSpec], out_dir: Path, monkeypatch) -> Audit:
    """Make the spec and build its FMU into ``out_dir``, recording what is read."""
    rules = out_dir / "gcc-dependencies.d"
    monkeypatch.setenv("SUNPRO_DEPENDENCIES", str(rules))
    error = None
    with _recording() as (opened, code):
        spec = make_spec()
        try:
            if spec.kind == "python":
                build_python_fmu(spec, out_dir)
            else:
                write_source_fmu(spec, out_dir)
        except Exception as exc:  # noqa: BLE001 - a failed build is a result here
            error = exc
    read = _in_repository(opened) | _in_repository(code) | _headers(rules, spec)
    return Audit(spec, read, error)


@pytest.mark.parametrize("name", project.NAMES)
def test_a_build_reads_only_its_spec(name, tmp_path, monkeypatch):
    result = audit(SPECS[name], tmp_path, monkeypatch)
    assert result.error is None
    assert (tmp_path / f"{name}.fmu").is_file()
    assert result.outside == set()
    # the recording sees the build: its bundled or carried files and its fmukit modules
    assert FMUKIT / "model_description.py" in result.read
    carried = result.spec.python_files or result.spec.c_files
    assert {Path(p).resolve() for p in carried.values()} <= result.read


def test_the_headers_are_recorded(tmp_path, monkeypatch):
    result = audit(SPECS[project.NATIVE_PLANT], tmp_path, monkeypatch)
    headers = _headers(tmp_path / "gcc-dependencies.d", result.spec)
    assert {ROOT / "fmu_plant" / "model" / "generated" / "whipple.h",
            ROOT / "fmu_plant" / "fmu" / "native" / "plant_model.h",
            FMUKIT / "native" / "fmi2_instance.h"} <= headers


def _without(spec: FmuSpec, field: str, key) -> FmuSpec:
    value = getattr(spec, field)
    if isinstance(value, tuple):
        assert key in value
        return dataclasses.replace(spec, **{field: tuple(v for v in value if v != key)})
    assert key in value
    return dataclasses.replace(spec, **{field: {k: v for k, v in value.items() if k != key}})


@pytest.mark.parametrize("name, field, key", [
    (project.NATIVE_CONTROLLER, "c_files", "controller_law.h"),
    (project.NATIVE_PLANT, "c_files", "whipple.h"),
    (project.CONTROLLER, "python_files", "bikefmu_controller_model/laws.py"),
    (project.PLANT, "python_files", "bikefmu_plant_model/model/params.py"),
    (project.CONTROLLER, "build_files", FMUKIT / "model_description.py"),
    (project.NATIVE_PLANT, "build_files", ROOT / "fmu_plant" / "fmu" / "native_table.py"),
])
def test_a_spec_without_one_input_fails_the_check(name, field, key, tmp_path, monkeypatch):
    """Self-test: the build fails, or it reads the dropped file."""
    result = audit(lambda: _without(SPECS[name](), field, key), tmp_path, monkeypatch)
    assert not result.within_spec
    if result.error is None:
        assert result.outside == {key}
    else:
        assert isinstance(result.error, NativeBuildError | ImportError), result.error


def test_the_cache_key_is_the_specs_inputs(tmp_path, monkeypatch):
    """source_files is the spec's input files; editing a file of the FMI layer (missed by the
    hand-kept list this replaced) changes the native FMUs' keys only."""
    for name in project.NAMES:
        assert project.source_files(name) == list(project.fmu_spec(name).input_files())
    names = set().union(*(project.source_files(n) for n in project.NAMES))
    for path in names:
        target = tmp_path / path.relative_to(ROOT)
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(path, target)
    before = {n: project.source_hash(n) for n in project.NAMES}
    monkeypatch.setattr(project, "ROOT", tmp_path)
    assert {n: project.source_hash(n) for n in project.NAMES} == before
    layer = tmp_path / "fmukit" / "native" / "fmi2_variables.c"
    layer.write_bytes(layer.read_bytes() + b"\n")
    after = {n: project.source_hash(n) for n in project.NAMES}
    assert {n for n in project.NAMES if after[n] != before[n]} == {
        project.NATIVE_CONTROLLER, project.NATIVE_PLANT}
