"""The platforms a native FMU carries binaries for, and their compilation with zig.

:data:`PLATFORMS` is the one list: each :class:`Platform` is a folder ``binaries/<folder>``
of an FMU, the file extension of its shared library and the zig targets it is compiled for
(one; or two, the slices of a universal Mach-O binary):

* ``linux64``: x86-64 GNU/Linux, glibc 2.17 or later (``x86_64-linux-gnu.2.17``);
* ``aarch64-linux``: 64-bit ARM GNU/Linux, glibc 2.17 or later (FMI 2.0 names no ARM
  platform; FMI 2.0.4 refers other platforms to the platform tuples of FMI 3.0);
* ``win64``: x86-64 Windows (MinGW-w64 on the Universal C Runtime, ``x86_64-windows-gnu``);
* ``darwin64``: macOS, a universal binary of x86-64 (macOS 11 or later) and arm64, so that
  importers that load ``darwin64`` on Apple silicon (FMPy) run it natively;
* ``aarch64-darwin``: the arm64 slice alone, for importers that look for the FMI 3.0 tuple.

:func:`compile_platforms` compiles a set of C files for every platform with ``zig cc``
(``ziglang`` from PyPI, or the zig of ``$BIKEFMU_ZIG``), each target in its own process
(``os.cpu_count()`` at a time), every flag of :data:`CFLAGS` kept: ``-O2 -std=c99
-ffp-contract=off -fvisibility=hidden``.  zig caches compiled objects and its C libraries in
its global cache (``~/.cache/zig``, or ``$ZIG_GLOBAL_CACHE_DIR``), keyed on the paths of the
compiled files too: the sources are staged there under a hash of their content.  The first
build of a target compiles that target's C runtime (minutes for Windows); later builds of
unchanged sources only read the cache.  The binaries are byte-identical from build to build
(no debug information, no build paths, PE time stamp 0, content-derived Mach-O UUIDs).

GNU/Linux binaries include ``native/glibc_versions.h`` (every libc and libm reference bound
to glibc's base version: loadable on glibc 2.17, and glibc's functions, not the compiler
runtime's); the x86-64 one keeps its symbol table (the kernels' AVX2 clones are visible).

Like gcc, the build honours ``SUNPRO_DEPENDENCIES=<file>``: it appends to ``<file>`` the
make rule of every compiled file (of every target).
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import re
import struct
import subprocess
import tempfile
import threading
from collections.abc import Iterable, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from .errors import BikefmuError

#: the header every GNU/Linux binary's files include (-include)
GLIBC_VERSIONS = Path(__file__).resolve().parent / "native" / "glibc_versions.h"
#: the compiler flags of every target
CFLAGS = ("-O2", "-g0", "-std=c99", "-ffp-contract=off", "-fvisibility=hidden")
#: the environment variable naming a zig executable to use instead of ziglang's
ZIG_ENV = "BIKEFMU_ZIG"
#: the environment variable naming a file for the make rules of the compiled files (as gcc's)
_DEPENDENCIES = "SUNPRO_DEPENDENCIES"
_TIMEOUT = 1800  # s, one compile (a cold Windows C runtime takes some minutes on 2 cores)


class NativeBuildError(BikefmuError, RuntimeError):
    """The compiler is missing or failed (the message, one line, names the target and why)."""


@dataclass(frozen=True)
class Platform:
    """A folder ``binaries/<folder>`` of a native FMU."""

    #: the folder name under binaries/
    folder: str
    #: the shared library's extension (".so", ".dll", ".dylib")
    extension: str
    #: the zig targets: one, or the slices of a universal Mach-O binary
    targets: tuple[str, ...]


PLATFORMS: tuple[Platform, ...] = (
    Platform("linux64", ".so", ("x86_64-linux-gnu.2.17",)),
    Platform("aarch64-linux", ".so", ("aarch64-linux-gnu.2.17",)),
    Platform("win64", ".dll", ("x86_64-windows-gnu",)),
    Platform("darwin64", ".dylib", ("x86_64-macos.11.0", "aarch64-macos.11.0")),
    Platform("aarch64-darwin", ".dylib", ("aarch64-macos.11.0",)),
)


def zig() -> Path:
    """The zig executable: ``$BIKEFMU_ZIG``, else that of the ``ziglang`` package.

    Raises:
        NativeBuildError: if there is none.
    """
    configured = os.environ.get(ZIG_ENV)
    if configured:
        path = Path(configured)
    else:
        spec = importlib.util.find_spec("ziglang")
        if spec is None or not spec.submodule_search_locations:
            raise NativeBuildError(f"{_name(PLATFORMS[0])}: zig not found: building a native "
                                   f"FMU needs it (pip install ziglang, or set {ZIG_ENV})")
        path = Path(spec.submodule_search_locations[0]) / ("zig.exe" if os.name == "nt"
                                                           else "zig")
    if not path.is_file():
        raise NativeBuildError(f"{_name(PLATFORMS[0])}: zig not found at {path} (pip install "
                               f"ziglang, or set {ZIG_ENV} to a zig executable)")
    return path


def _name(platform: Platform, target: str | None = None) -> str:
    return f"{platform.folder} ({target or ', '.join(platform.targets)})"


def _os(target: str) -> str:
    return target.split("-")[1].split(".")[0]  # linux, windows, macos


def compile_flags(target: str) -> tuple[str, ...]:
    """The flags compiling C files for ``target`` (besides the files, -I, -o)."""
    extra = ("-fPIC", "-include", str(GLIBC_VERSIONS)) if _os(target) == "linux" else ()
    return ("-target", target, *CFLAGS, *extra)


def link_flags(target: str, library: str) -> tuple[str, ...]:
    """The flags linking the shared library named ``library`` for ``target``: Windows and
    macOS stripped (their symbol tables and a PDB would carry build paths), the Mach-O
    install name the bare file name."""
    system = _os(target)
    extra = {"windows": ("-s",), "macos": ("-s", f"-Wl,-install_name,{library}")}
    return ("-shared", *extra.get(system, ()))


def _run(command: list[str], cwd: Path, what: str) -> str:
    try:
        proc = subprocess.run(command, cwd=cwd, capture_output=True, text=True,
                              timeout=_TIMEOUT, check=False)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise NativeBuildError(f"{what}: {exc}") from None
    if proc.returncode != 0:
        lines = [ln.strip() for ln in proc.stderr.splitlines() if ln.strip()]
        reason = next((ln for ln in lines if "error" in ln), lines[-1] if lines else "")
        raise NativeBuildError(f"{what}: zig cc failed (exit {proc.returncode}): {reason}")
    return proc.stdout


def _build(zig_exe: Path, target: str, platform: Platform, sources_dir: Path,
           files: tuple[str, ...], headers: tuple[Path, ...], work: Path, name: str) -> bytes:
    """One zig cc compiling and linking ``files`` for ``target``: the library's bytes."""
    library = work / target / f"{name}{platform.extension}"
    library.parent.mkdir(parents=True)
    includes = [arg for h in headers for arg in ("-I", str(h))]
    _run([str(zig_exe), "cc", *compile_flags(target), *includes,
          *link_flags(target, library.name), "-o", str(library), *files, "-lm"], sources_dir,
         f"{_name(platform, target)} building {library.name} from {', '.join(files)}")
    data = library.read_bytes()
    if _os(target) == "linux":
        return strip_elf_debug(data)
    if _os(target) == "windows":
        return zero_pe_timestamp(data)
    return data


def _dependencies(zig_exe: Path, target: str, sources_dir: Path, file: str,
                  headers: tuple[Path, ...]) -> str:
    """The make rule of ``file`` compiled for ``target`` (zig cc -M)."""
    includes = [arg for h in headers for arg in ("-I", str(h))]
    return _run([str(zig_exe), "cc", *compile_flags(target), *includes, "-M", file],
                sources_dir, f"{target}: the headers of {file}")


def zero_pe_timestamp(data: bytes) -> bytes:
    """A PE file with its COFF header's time stamp 0 (zig's linker writes the build time)."""
    out = bytearray(data)
    (pe,) = struct.unpack_from("<I", out, 0x3C)
    if out[pe:pe + 4] != b"PE\0\0":
        raise ValueError("not a PE file")
    struct.pack_into("<I", out, pe + 8, 0)
    return bytes(out)


def strip_elf_debug(data: bytes) -> bytes:
    """A 64-bit little-endian ELF file without the contents of its ``.debug*`` sections (zig's
    C runtime object carries DWARF even with -g0; ``-s`` would drop the symbol table too).

    The debug sections stay in the section table, empty (``SHT_NOBITS``, size 0), so that no
    section index changes; the sections after the loaded segments move down; nothing that is
    loaded moves.
    """
    if data[:6] != b"\x7fELF\x02\x01":
        raise ValueError("not a 64-bit little-endian ELF file")
    phoff, shoff = struct.unpack_from("<QQ", data, 0x20)
    phentsize, phnum, shentsize, shnum, shstrndx = struct.unpack_from("<HHHHH", data, 0x36)
    layout = "<IIQQQQIIQQ"  # name, type, flags, addr, offset, size, link, info, align, entsize
    sections = [list(struct.unpack_from(layout, data, shoff + i * shentsize))
                for i in range(shnum)]
    names = data[sections[shstrndx][4]:sections[shstrndx][4] + sections[shstrndx][5]]
    loaded = max(struct.unpack_from("<Q", data, phoff + i * phentsize + 8)[0]
                 + struct.unpack_from("<Q", data, phoff + i * phentsize + 32)[0]
                 for i in range(phnum))
    nobits = 8
    out = bytearray(data[:loaded])
    for section in sorted((s for s in sections if s[1] != nobits and s[4] >= loaded),
                          key=lambda s: s[4]):
        name = names[section[0]:names.index(b"\0", section[0])]
        if name.startswith(b".debug"):
            section[1], section[4], section[5] = nobits, len(out), 0
            continue
        content = data[section[4]:section[4] + section[5]]
        out += b"\0" * (-len(out) % max(section[8], 1))
        section[4] = len(out)
        out += content
    out += b"\0" * (-len(out) % 8)
    struct.pack_into("<Q", out, 0x28, len(out))
    for section in sections:
        out += struct.pack(layout, *section)
    return bytes(out)


def universal_macho(slices: Iterable[bytes]) -> bytes:
    """A universal ("fat") Mach-O file of thin 64-bit Mach-O ``slices``: the fat header, then
    each slice, in the given order, at a 16 KiB boundary (arm64's page size)."""
    slices = list(slices)
    align = 1 << 14
    out = bytearray(struct.pack(">II", 0xCAFEBABE, len(slices)))
    offset = 8 + 20 * len(slices)
    for data in slices:
        magic, cputype, cpusubtype = struct.unpack_from("<IiI", data)
        if magic != 0xFEEDFACF:
            raise ValueError("a slice is not a 64-bit little-endian Mach-O file")
        offset += -offset % align
        out += struct.pack(">iIIII", cputype, cpusubtype & 0x00FFFFFF, offset, len(data), 14)
        offset += len(data)
    for data in slices:
        out += b"\0" * (-len(out) % align) + data
    return bytes(out)


def zig_cache(zig_exe: Path) -> Path:
    """zig's global cache folder (``zig env``: ``~/.cache/zig`` or ``$ZIG_GLOBAL_CACHE_DIR``)."""
    found = re.search(r'\.global_cache_dir = "((?:[^"\\]|\\.)*)"',
                      _run([str(zig_exe), "env"], Path.cwd(), "zig env"))
    if found is None:
        raise NativeBuildError(f"zig env ({zig_exe}) names no global cache folder")
    return Path(found.group(1).encode().decode("unicode_escape"))


def stage_sources(sources: Mapping[str, bytes], cache: Path) -> Path:
    """The folder ``<cache>/bikefmu-sources/<key>`` holding ``sources`` ({name: content}),
    ``<key>`` a hash of them: a rebuild of the same sources compiles the same paths, which
    zig's cache keys its objects on.  Safe for concurrent builds (each file is renamed into
    place)."""
    digest = hashlib.sha256()
    for file in sorted(sources):
        digest.update(file.encode() + b"\0" + sources[file] + b"\0")
    folder = Path(cache) / "bikefmu-sources" / digest.hexdigest()[:16]
    folder.mkdir(parents=True, exist_ok=True)
    for file, content in sources.items():
        path = folder / file
        if not path.is_file() or path.read_bytes() != content:
            partial = path.with_name(f".{file}.{os.getpid()}.{threading.get_ident()}")
            partial.write_bytes(content)
            partial.replace(path)
    return folder


def compile_platforms(sources: Mapping[str, bytes], compiled: tuple[str, ...], name: str,
                      headers: tuple[Path, ...],
                      platforms: tuple[Platform, ...] = PLATFORMS) -> dict[str, bytes]:
    """{``binaries/<folder>/<name><extension>``: content} of the ``compiled`` files among
    ``sources`` ({name: content}: the C files and the headers they include, besides those in
    ``headers``) built for each of ``platforms``; the sources are staged in zig's cache
    (:func:`stage_sources`).  The targets build concurrently, ``os.cpu_count()`` at a time.

    Raises:
        NativeBuildError: if zig is missing or fails (naming the platform and target).
    """
    zig_exe = zig()
    sources_dir = stage_sources(sources, zig_cache(zig_exe))
    targets = list(dict.fromkeys(t for p in platforms for t in p.targets))
    owner = {t: next(p for p in platforms if t in p.targets) for t in targets}
    with tempfile.TemporaryDirectory(prefix="bikefmu_native_") as work, \
            ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        jobs = {t: pool.submit(_build, zig_exe, t, owner[t], sources_dir, compiled, headers,
                               Path(work), name) for t in targets}
        rules = [pool.submit(_dependencies, zig_exe, t, sources_dir, f, headers)
                 for t in targets for f in compiled] if _DEPENDENCIES in os.environ else []
        thin = {t: job.result() for t, job in jobs.items()}
        _record_dependencies([rule.result() for rule in rules])
    out = {}
    for platform in platforms:
        parts = [thin[t] for t in platform.targets]
        data = parts[0] if len(parts) == 1 else universal_macho(parts)
        out[f"binaries/{platform.folder}/{name}{platform.extension}"] = data
    return out


def _record_dependencies(rules: list[str]) -> None:
    """Append the make rules to ``$SUNPRO_DEPENDENCIES``, if it is set (as gcc does)."""
    if rules:
        with open(os.environ[_DEPENDENCIES].split()[0], "a", encoding="utf-8") as fh:
            fh.writelines(rule.rstrip("\n") + "\n" for rule in rules)
