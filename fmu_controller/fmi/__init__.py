"""FMI support shared by the project's FMUs (standard library only).

``archive``: deterministic archives and GUIDs; ``pythonfmu_build``: building a pythonfmu FMU
with units, output dependencies and initial unknowns; ``export_library``: the build of the
patched pythonfmu export library (sources in ``pythonfmu_export/``) the Python FMUs carry;
``slave``: the runtime support bundled into every Python FMU.
"""
