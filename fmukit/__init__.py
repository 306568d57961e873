"""The FMU toolkit every FMU of the project shares (standard library only; pythonfmu, FMPy and
a C compiler are used lazily, by the builds).

    from fmukit import Variable, PythonFmu, SourceFmu, write_source_fmu

* ``table``: declared variable tables (:class:`Variable`: name, causality, type, unit, start,
  range and check, description, dependencies) and the range predicates;
* ``slave``: the runtime every Python FMU bundles (life cycle, refusals, table-driven get/set);
* ``pythonfmu_build``: building a pythonfmu FMU reproducibly from a table (:class:`PythonFmu`),
  with the patched export library (``export_library``, sources in ``pythonfmu_export/``);
* ``source_fmu``: the FMI 2.0 layer of the native FMUs (``native/``) and the build of a source
  FMU (:class:`SourceFmu`);
* ``archive``: deterministic archives and content GUIDs;
* ``c_translate``: the Python-subset-to-C translator; ``codegen``: the command line of every
  code generator (write, or ``--check`` freshness).
"""

from .archive import serialize_xml, set_content_guid, write_deterministic_zip
from .c_translate import TranslationError, c_double, c_string, translate
from .pythonfmu_build import PythonFmu
from .source_fmu import NativeBuildError, SourceFmu, fmi2_headers, write_source_fmu
from .table import RangeError, Variable

__all__ = [
    "NativeBuildError", "PythonFmu", "RangeError", "SourceFmu", "TranslationError", "Variable",
    "c_double", "c_string", "fmi2_headers", "serialize_xml", "set_content_guid", "translate",
    "write_deterministic_zip", "write_source_fmu",
]
