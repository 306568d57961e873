"""The FMU toolkit every FMU of the project shares (standard library only; pythonfmu, FMPy and
a C compiler are used lazily, by the builds).

    from fmukit import FmuSpec, Variable, build_python_fmu, write_source_fmu

* ``table``: declared variable tables (:class:`Variable`: name, causality, type, unit, start,
  range and check, description, dependencies) and the range predicates;
* ``spec``: the build spec of one FMU (:class:`FmuSpec`: names, table, capabilities, every file
  its build reads), from which ``model_description`` writes every FMU's
  ``modelDescription.xml``;
* ``slave``: the runtime every Python FMU bundles (life cycle, refusals, table-driven get/set);
* ``pythonfmu_build``: building a Python FMU reproducibly from its spec
  (:func:`build_python_fmu`), with the patched export library (``export_library``, sources in
  ``pythonfmu_export/``);
* ``source_fmu``: the FMI 2.0 layer of the native FMUs (``native/``) and the build of a source
  FMU from its spec (:func:`write_source_fmu`); ``platforms``: the platforms of its binaries
  and their cross compilation with zig;
* ``archive``: deterministic archives and content GUIDs;
* ``c_translate``: the Python-subset-to-C translator; ``codegen``: the command line of every
  code generator (write, or ``--check`` freshness).
"""

from .archive import serialize_xml, set_content_guid, write_deterministic_zip
from .c_translate import TranslationError, c_double, c_string, translate
from .platforms import NativeBuildError
from .pythonfmu_build import build_python_fmu
from .source_fmu import fmi2_headers, write_source_fmu
from .spec import Capabilities, FmuSpec, PythonPackaging
from .table import RangeError, Variable

__all__ = [
    "Capabilities", "FmuSpec", "NativeBuildError", "PythonPackaging", "RangeError",
    "TranslationError", "Variable", "build_python_fmu", "c_double", "c_string", "fmi2_headers",
    "serialize_xml", "set_content_guid", "translate",
    "write_deterministic_zip", "write_source_fmu",
]
