"""FMI support shared by the project's FMUs (standard library only).

``archive``: deterministic archives and GUIDs; ``pythonfmu_build``: building a pythonfmu FMU
with units and output dependencies; ``guard``: the runtime support bundled into every Python
FMU.
"""
