"""A scenario for third-party co-simulation engines: SSP 1.0 packages and OSP system
structures."""

from cosim.export.osp import write_osp
from cosim.export.ssp import ExportWarning, write_ssp

__all__ = ["ExportWarning", "write_osp", "write_ssp"]
