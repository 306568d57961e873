"""``python -m fmu_plant.model.codegen [--check]``: every plant generator from one derivation."""

from fmukit import codegen as command

from . import modelica, whipple
from .derivation import derive


def generate() -> dict:
    """{path: text} of every generated plant file."""
    d = derive()
    return {**whipple.generate(d), **modelica.generate(d)}


if __name__ == "__main__":
    raise SystemExit(command.run(generate, __doc__.splitlines()[0]))
