"""The import and export tables of every binary of both native FMUs: each exports the FMI 2.0
co-simulation functions and needs nothing a user may not have.

* ELF (linux64, aarch64-linux): needs libc.so.6 and libm.so.6 only, every symbol version at
  most GLIBC_2.17, and no C library function defined inside (zig's compiler runtime defines
  some: they must not take the place of glibc's);
* PE (win64): imports from KERNEL32.dll and the Universal C Runtime's API sets
  (api-ms-win-crt-*.dll) only: no libgcc_s, libwinpthread or libstdc++ DLL;
* Mach-O (darwin64: x86_64 and arm64 slices; aarch64-darwin: arm64): exports the FMI
  functions (and the linker's own two symbols of the image header), every undefined symbol
  bound to /usr/lib/libSystem.B.dylib, the install name the bare file name, arm64 signed.

Read with pyelftools, pefile and macholib (the test extras).
"""

from __future__ import annotations

import io
import re
import struct
import zipfile
from pathlib import Path

import pytest
from hosts import FMI2_CO_SIMULATION

from fmu_controller.build_native import build_native_controller_fmu
from fmu_plant.fmu.build_native import build_native_plant_fmu
from fmukit.platforms import PLATFORMS, universal_macho

elffile = pytest.importorskip("elftools.elf.elffile", reason="pip install pyelftools")
pefile = pytest.importorskip("pefile", reason="pip install pefile")
macho = pytest.importorskip("macholib.MachO", reason="pip install macholib")

pytestmark = pytest.mark.slow  # two FMU builds for five platforms

#: the C library functions the compiler runtime might define (they must come from glibc)
LIBC_NAMES = {"sin", "cos", "tan", "exp", "log", "pow", "sqrt", "ceil", "floor", "fmod",
              "fmin", "fmax", "hypot", "memcpy", "memset", "memmove", "memcmp", "strlen"}
#: the FMU binaries' folders -> (format, architecture(s))
EXPECTED = {"linux64": ("elf", "x64"), "aarch64-linux": ("elf", "AArch64"),
            "win64": ("pe", "x64"), "darwin64": ("macho", ("x86_64", "arm64")),
            "aarch64-darwin": ("macho", ("arm64",))}
#: what zig's Mach-O linker exports besides (the image's own header, in each image)
MACHO_LINKER_SYMBOLS = {"_mh_dylib_header", "__dso_handle"}
CPU_TYPES = {0x01000007: "x86_64", 0x0100000C: "arm64"}


@pytest.fixture(scope="module")
def binaries(tmp_path_factory) -> dict[tuple[str, str], bytes]:
    """(FMU, platform folder) -> the binary's bytes, of both native FMUs."""
    out = tmp_path_factory.mktemp("native")
    found = {}
    for fmu in (build_native_plant_fmu(out), build_native_controller_fmu(out)):
        with zipfile.ZipFile(fmu) as zf:
            for name in zf.namelist():
                if name.startswith("binaries/"):
                    _, folder, file = name.split("/")
                    assert file.startswith(fmu.stem + ".")
                    found[fmu.stem, folder] = zf.read(name)
    return found


def _of(binaries, folder):
    return [(fmu, data) for (fmu, f), data in binaries.items() if f == folder]


def test_every_platform_of_the_list(binaries):
    assert {p.folder for p in PLATFORMS} == set(EXPECTED)
    assert {f for _, f in binaries} == set(EXPECTED)
    assert len(binaries) == 2 * len(EXPECTED)


@pytest.mark.parametrize("folder", ["linux64", "aarch64-linux"])
def test_elf_needs_libc_and_libm_of_glibc_2_17(binaries, folder):
    for fmu, data in _of(binaries, folder):
        elf = elffile.ELFFile(io.BytesIO(data))
        assert elf["e_machine"] == {"linux64": "EM_X86_64", "aarch64-linux": "EM_AARCH64"}[folder]
        dynamic = elf.get_section_by_name(".dynamic")
        needed = {tag.needed for tag in dynamic.iter_tags() if tag.entry.d_tag == "DT_NEEDED"}
        assert needed <= {"libc.so.6", "libm.so.6"} and "libc.so.6" in needed, (fmu, needed)
        versions = {aux.name for _, auxes in elf.get_section_by_name(".gnu.version_r")
                    .iter_versions() for aux in auxes}
        assert versions and all(_glibc(v) <= (2, 17) for v in versions), (fmu, versions)
        dynsym = elf.get_section_by_name(".dynsym")
        exported = {s.name for s in dynsym.iter_symbols()
                    if s["st_shndx"] != "SHN_UNDEF" and s["st_info"]["bind"] == "STB_GLOBAL"}
        imported = {s.name for s in dynsym.iter_symbols() if s["st_shndx"] == "SHN_UNDEF"
                    and s.name}
        assert exported == FMI2_CO_SIMULATION, fmu
        symtab = elf.get_section_by_name(".symtab")
        defined = {s.name for s in symtab.iter_symbols() if s["st_shndx"] != "SHN_UNDEF"}
        assert defined & LIBC_NAMES == set(), fmu  # glibc's, not the compiler runtime's
        assert not any(s.name.startswith(".debug") and s.data_size
                       for s in elf.iter_sections())
        if fmu == "BicyclePlantNative":
            assert {"sin", "cos", "sqrt", "log"} <= imported


def _glibc(version: str) -> tuple[int, ...]:
    found = re.fullmatch(r"GLIBC_(\d+(?:\.\d+)*)", version)
    assert found, version
    return tuple(int(p) for p in found.group(1).split("."))


def test_pe_imports_kernel32_and_the_ucrt_only(binaries):
    for fmu, data in _of(binaries, "win64"):
        pe = pefile.PE(data=data)
        assert pe.FILE_HEADER.Machine == pefile.MACHINE_TYPE["IMAGE_FILE_MACHINE_AMD64"]
        assert pe.FILE_HEADER.TimeDateStamp == 0  # reproducible
        dlls = {entry.dll.decode().lower() for entry in pe.DIRECTORY_ENTRY_IMPORT}
        assert "kernel32.dll" in dlls
        assert all(d == "kernel32.dll" or re.fullmatch(r"api-ms-win-crt-[a-z]+-l1-1-0\.dll", d)
                   for d in dlls), (fmu, dlls)
        exported = {s.name.decode() for s in pe.DIRECTORY_ENTRY_EXPORT.symbols}
        assert exported == FMI2_CO_SIMULATION, fmu


@pytest.mark.parametrize("folder", ["darwin64", "aarch64-darwin"])
def test_macho_exports_the_fmi_functions_and_needs_libsystem_only(binaries, folder, tmp_path):
    from macholib.SymbolTable import SymbolTable

    for fmu, data in _of(binaries, folder):
        path = tmp_path / f"{fmu}.dylib"
        path.write_bytes(data)
        parsed = macho.MachO(str(path))
        slices = [CPU_TYPES[h.header.cputype] for h in parsed.headers]
        assert tuple(slices) == EXPECTED[folder][1], fmu
        for header in parsed.headers:
            commands = {cmd[0].get_cmd_name(): cmd for cmd in header.commands}
            (install_name,) = [c[2].rstrip(b"\0").decode() for c in header.commands
                               if c[0].get_cmd_name() == "LC_ID_DYLIB"]
            assert install_name == f"{fmu}.dylib"
            libraries = [c[2].rstrip(b"\0").decode() for c in header.commands
                         if c[0].get_cmd_name() == "LC_LOAD_DYLIB"]
            assert libraries == ["/usr/lib/libSystem.B.dylib"], (fmu, libraries)
            if CPU_TYPES[header.header.cputype] == "arm64":
                assert "LC_CODE_SIGNATURE" in commands  # arm64 code runs signed only
            table = SymbolTable(parsed, header)
            exported = {name.decode().removeprefix("_") for _, name in table.extdefsyms}
            assert exported == FMI2_CO_SIMULATION | MACHO_LINKER_SYMBOLS, fmu
            for entry, name in table.undefsyms:  # two-level namespace: library ordinal 1
                assert (entry.n_desc >> 8) & 0xFF == 1, (fmu, name)


def test_universal_macho_layout():
    """The fat header: big-endian, each slice at a 16 KiB boundary, its CPU type read from
    the slice."""
    x86 = struct.pack("<IiI", 0xFEEDFACF, 0x01000007, 3) + b"x" * 100
    arm = struct.pack("<IiI", 0xFEEDFACF, 0x0100000C, 0) + b"a" * 50
    fat = universal_macho([x86, arm])
    assert struct.unpack_from(">II", fat) == (0xCAFEBABE, 2)
    first = struct.unpack_from(">iIIII", fat, 8)
    second = struct.unpack_from(">iIIII", fat, 28)
    assert first == (0x01000007, 3, 16384, len(x86), 14)
    assert second == (0x0100000C, 0, 32768, len(arm), 14)
    assert fat[16384:16384 + len(x86)] == x86 and fat[32768:] == arm
    with pytest.raises(ValueError, match="not a 64-bit"):
        universal_macho([b"\0" * 32])


def test_the_zig_cache_holds_the_staged_sources(binaries):
    """The sources are compiled from zig's cache folder (so that rebuilds hit its cache)."""
    from fmukit.platforms import zig, zig_cache

    staged = zig_cache(zig()) / "bikefmu-sources"
    assert any(Path(p, "plant_model.c").is_file() for p in staged.iterdir())
