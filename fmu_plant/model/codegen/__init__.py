"""Offline code generators of the plant (sympy; ``pip install -e ".[dev]"``).

``python -m fmu_plant.model.codegen [--check]`` derives the Whipple equations once and writes (or,
with ``--check``, compares) ``fmu_plant/model/generated/whipple.py``, ``whipple.h`` and
``modelica.py``; ``python -m fmu_plant.model.codegen.whipple`` and ``.modelica`` run one generator.
"""
