"""Generate the C code of the native controller FMU from the one Python definition of the law.

``python -m fmu_controller.codegen.native_law [--check]`` rewrites (or compares)
``fmu_controller/native/controller_law.{h,c}``.

The scalar core of ``fmu_controller/laws.py`` (the functions in ``CORE``, with the parameter
predicates of ``fmukit.table``) is written in the subset of Python that
:mod:`fmukit.c_translate` turns into C, a call of another core function becoming its C name
(``PREFIX`` + name).

The tables are evaluated, not translated: the value references of the controller's variables
(their positions in ``fmu_controller.variables.TABLE``), the law names (``laws.LAWS``, the items of
the Enumeration ``variables.LAW``: law ``laws.LAWS[i]`` has the value ``i + 1``), and for every Real
parameter its start value (``ControlLaw()``), per law the allowed range text and predicate
of ``laws.parameter_checks``, and whether it is tunable (its variable's ``tunable``).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from fmu_controller import laws, variables
from fmukit import table
from fmukit.c_translate import TranslationError, c_double, c_prototype, c_string, translate
from fmukit.codegen import ROOT, run

COMMAND = "python -m fmu_controller.codegen.native_law"
OUT_DIR = ROOT / "fmu_controller" / "native"
H_OUTPUT = OUT_DIR / "controller_law.h"
C_OUTPUT = OUT_DIR / "controller_law.c"

#: the translated functions of fmu_controller/laws.py (predicates first: they are called later)
CORE = ("is_finite", "is_finite_positive", "is_finite_nonnegative", "is_positive",
        "clipped_steer", "advanced_intercept")
#: prefix of the C names of the core functions
PREFIX = "law_"
def value_references() -> dict[str, int]:
    """Variable name -> value reference (its position in the controller's variable table)."""
    return {v.name: vr for vr, v in enumerate(variables.TABLE)}


def header(path: Path) -> str:
    sources = [Path(m.__file__) for m in (laws, table, variables)]
    digest = hashlib.sha256(b"".join(f.read_bytes() for f in sources)).hexdigest()[:16]
    return (f"/* {path.name}: GENERATED CODE, do not edit.\n"
            " *\n"
            f" * Regenerate from the repository root with: {COMMAND}\n"
            " * Generated from fmu_controller/laws.py, variables.py and fmukit/table.py\n"
            f" * (sha256 {digest}).\n"
            " */\n")


def generate() -> dict[Path, str]:
    """{path: text} of fmu_controller/native/controller_law.h and controller_law.c."""
    refs = value_references()
    defaults = laws.ControlLaw()
    checks = {law: laws.parameter_checks(law) for law in laws.LAWS}
    names = list(checks[laws.LAWS[0]])
    core = [getattr(laws, name) for name in CORE]

    h = [header(H_OUTPUT), "#ifndef BIKEFMU_CONTROLLER_LAW_H", "#define BIKEFMU_CONTROLLER_LAW_H",
         "", '#include "fmu_symbol.h"', "",
         "/* the external names, prefixed in a source FMU build (fmukit/native/fmu_symbol.h) */"]
    h += [f"#define {name} FMU_SYMBOL({name})"
          for name in ("law_names", "real_parameters", *(PREFIX + f for f in CORE))]
    h += ["", "/* value references of the controller FMU's variables */"]
    h += [f"#define VR_{name.upper()} {vr}u" for name, vr in refs.items()]
    h += ["", "/* the Enumeration parameter law: the law of value v is law_names[v - 1]; LAW_START is",
          " * its start value */",
          f"#define N_LAWS {len(laws.LAWS)}",
          f"#define LAW_MODIFIED {variables.LAW.value('modified')}",
          f"#define LAW_START {variables.LAW.value(defaults.law)}",
          "extern const char *const law_names[N_LAWS];",
          "", "/* the Real parameters, in the order of ControlLaw's fields */",
          f"#define N_REAL_PARAMETERS {len(names)}"]
    h += [f"#define P_{name.upper()} {i}" for i, name in enumerate(names)]
    h += ["", "typedef struct {",
          "    const char *name;",
          "    unsigned int value_reference;",
          "    double start;",
          "    const char *allowed[N_LAWS];     /* allowed range per law (index v - 1), as text */",
          "    int (*valid[N_LAWS])(double v);  /* its predicate per law (index v - 1) */",
          "    int tunable;                     /* may be set after initialization */",
          "} RealParameter;", "",
          "extern const RealParameter real_parameters[N_REAL_PARAMETERS];", ""]
    h += [c_prototype(f, PREFIX, CORE) for f in core]
    h += ["", "#endif", ""]

    c = [header(C_OUTPUT), "#include <math.h>", "", '#include "controller_law.h"', "",
         "const char *const law_names[N_LAWS] = {"
         + ", ".join(c_string(law) for law in laws.LAWS) + "};", "",
         "const RealParameter real_parameters[N_REAL_PARAMETERS] = {"]
    table_of = table.named(variables.TABLE)
    for name in names:
        for law in laws.LAWS:
            if checks[law][name][1].__name__ not in CORE:
                raise TranslationError(f"the predicate of {name} (law {law!r}) is not in CORE")
        allowed = ", ".join(c_string(checks[law][name][0]) for law in laws.LAWS)
        valid = ", ".join(PREFIX + checks[law][name][1].__name__ for law in laws.LAWS)
        c.append(f"    {{{c_string(name)}, {refs[name]}u, {c_double(getattr(defaults, name))}, "
                 f"{{{allowed}}}, {{{valid}}}, {int(table_of[name].tunable)}}},")
    c += ["};", ""]
    c += [translate(f, PREFIX, CORE) for f in core]
    return {H_OUTPUT: "\n".join(h), C_OUTPUT: "\n".join(c)}


def main(argv=None) -> int:
    return run(generate, __doc__.splitlines()[0], argv)


if __name__ == "__main__":
    raise SystemExit(main())
