"""The native FMUs' Windows and aarch64 Linux binaries run: the closed loop of the shipped
scenario modified_straight_native in a C host that loads both FMUs' shared libraries
(tests/hosts/loaded_host.c with closed_loop.c, the loop of the HIL image), cross-compiled with
zig like the binaries, run under wine and under qemu-aarch64 (the Debian arm64 C library as
its sysroot).  Their rows equal those of the linux64 binaries (the same host, run here) to
1e-12; the linux64 rows equal bikefmu's bit for bit.  The two platforms' C libraries compute
sin, cos, log and pow their own ways, so their last bits may differ (tests/notes/platforms.md
has the measured differences)."""

from __future__ import annotations

import os
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from conftest import require_tool
from hosts import HOSTS, variables_header

from cosim import load_scenario, shipped_scenarios, simulate
from fmu_controller.build_native import build_native_controller_fmu
from fmu_plant.fmu.build_native import build_native_plant_fmu
from fmukit.platforms import zig
from fmukit.source_fmu import fmi2_headers

pytestmark = [pytest.mark.compiler, pytest.mark.native_host, pytest.mark.slow]

#: the C library of aarch64 Debian (libc6-arm64-cross): qemu-aarch64's -L sysroot
ARM64_SYSROOT = Path("/usr/aarch64-linux-gnu")
WARNINGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror")
#: the largest difference allowed between a platform's rows and linux64's
TOLERANCE = 1e-12
TIMEOUT = 900  # s: wine's first start sets up its prefix


@pytest.fixture(scope="module")
def native_fmus(tmp_path_factory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("native_fmus")
    return {"plant": build_native_plant_fmu(out), "controller": build_native_controller_fmu(out)}


@pytest.fixture(scope="module")
def libraries(native_fmus, tmp_path_factory) -> dict[str, list[Path]]:
    """FMU platform folder -> [plant library, controller library], unpacked."""
    out = tmp_path_factory.mktemp("binaries")
    found: dict[str, list[Path]] = {}
    for component in ("plant", "controller"):
        with zipfile.ZipFile(native_fmus[component]) as zf:
            for name in zf.namelist():
                if name.startswith("binaries/"):
                    path = out / name
                    path.parent.mkdir(parents=True, exist_ok=True)
                    path.write_bytes(zf.read(name))
                    found.setdefault(name.split("/")[1], []).append(path)
    return found


@pytest.fixture(scope="module")
def host(native_fmus, tmp_path_factory):
    """build(zig target) -> the loaded host compiled for it, warning-free."""
    out = tmp_path_factory.mktemp("host")
    (out / "hil_variables.h").write_text(variables_header(native_fmus))

    def build(target: str) -> Path:
        exe = out / (f"{target}.exe" if "windows" in target else target)
        libs = () if "windows" in target else ("-ldl",)
        proc = subprocess.run(
            [str(zig()), "cc", "-target", target, *WARNINGS, "-I", str(fmi2_headers()), "-I",
             str(out), "-o", str(exe), str(HOSTS / "loaded_host.c"),
             str(HOSTS / "closed_loop.c"), *libs, "-lm"], capture_output=True, text=True,
            timeout=TIMEOUT, check=False)
        assert proc.returncode == 0 and proc.stderr == "", proc.stderr[-3000:]
        return exe

    return build


def _rows(proc: subprocess.CompletedProcess) -> tuple[list[str], np.ndarray]:
    assert proc.returncode == 0, proc.stderr[-3000:]
    header, *lines = proc.stdout.splitlines()
    return header.split(), np.array([[float.fromhex(v) for v in line.split()] for line in lines])


@pytest.fixture(scope="module")
def linux64_rows(host, libraries):
    """The rows of the linux64 binaries (the host built for x86-64 glibc 2.17, run here)."""
    exe = host("x86_64-linux-gnu.2.17")
    return _rows(subprocess.run([str(exe), *map(str, libraries["linux64"])],
                                capture_output=True, text=True, timeout=TIMEOUT, check=False))


def test_the_loaded_linux64_binaries_equal_bikefmus_run(linux64_rows, project_fmu_cache):
    header, rows = linux64_rows
    scenario = load_scenario(shipped_scenarios()["modified_straight_native"].path)
    result = simulate(scenario, loop="compiled")
    assert result.status == "ok", result.reason
    assert header == ["time", *scenario.outputs.variables]
    expected = np.column_stack([result.data[name] for name in result.data.dtype.names])
    assert np.array_equal(rows, expected)
    assert np.ptp(result.data["plant.theta"]) > 1e-3  # the loop does something


def _compare(rows, reference):
    header, values = rows
    ref_header, ref_values = reference
    assert header == ref_header and values.shape == ref_values.shape
    difference = np.abs(values - ref_values)
    assert difference.max() <= TOLERANCE, (header[int(np.argmax(difference.max(axis=0)))],
                                           difference.max())


def test_the_win64_binaries_under_wine(host, libraries, linux64_rows):
    wine = require_tool("wine", "apt-get install wine64")
    exe = host("x86_64-windows-gnu")
    windows_paths = ["Z:" + str(p).replace("/", "\\") for p in libraries["win64"]]
    env = {**os.environ, "WINEDEBUG": "-all"}
    env.pop("DISPLAY", None)  # headless
    proc = subprocess.run([wine, str(exe), *windows_paths], capture_output=True, text=True,
                          timeout=TIMEOUT, env=env, check=False)
    _compare(_rows(proc), linux64_rows)


def test_the_aarch64_linux_binaries_under_qemu(host, libraries, linux64_rows):
    qemu = require_tool("qemu-aarch64", "apt-get install qemu-user")
    if not (ARM64_SYSROOT / "lib" / "ld-linux-aarch64.so.1").is_file():
        pytest.skip(f"no aarch64 C library in {ARM64_SYSROOT} (apt-get install "
                    f"libc6-arm64-cross)")
    exe = host("aarch64-linux-gnu.2.17")
    proc = subprocess.run([qemu, "-L", str(ARM64_SYSROOT), str(exe),
                           *map(str, libraries["aarch64-linux"])], capture_output=True,
                          text=True, timeout=TIMEOUT, check=False)
    _compare(_rows(proc), linux64_rows)
