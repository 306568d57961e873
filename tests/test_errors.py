"""Every exception of the project derives from fmukit.errors.BikefmuError (every warning from
BikefmuWarning, every interrupt from BikefmuInterrupt) and keeps a builtin base that says what
kind of error it is."""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import pytest

from fmukit.errors import BikefmuError, BikefmuInterrupt, BikefmuWarning

BASES = (BikefmuError, BikefmuWarning, BikefmuInterrupt)

PACKAGES = ("fmukit", "fmu_controller", "fmu_plant", "cosim")


def project_modules():
    for name in PACKAGES:
        package = importlib.import_module(name)
        yield package
        for info in pkgutil.walk_packages(package.__path__, f"{name}."):
            if info.name.endswith("__main__"):
                continue
            yield importlib.import_module(info.name)


def project_exceptions() -> dict[str, type]:
    found = {}
    for module in project_modules():
        for name, obj in vars(module).items():
            if (inspect.isclass(obj) and issubclass(obj, BaseException)
                    and obj.__module__ == module.__name__):
                found[f"{module.__name__}.{name}"] = obj
    return found


def test_every_exception_derives_from_the_project_bases():
    found = project_exceptions()
    assert len(found) >= 20, sorted(found)
    outside = [name for name, cls in found.items() if cls not in BASES
               and not issubclass(cls, BASES)]
    assert outside == []


@pytest.mark.parametrize("name, builtin", [
    ("cosim.engine.model.ScenarioError", ValueError),
    ("cosim.engine.files.WriteError", OSError),
    ("fmu_plant.model.params.ParameterError", ValueError),
    ("fmu_plant.model.whipple.PitchError", ArithmeticError),
    ("fmukit.platforms.NativeBuildError", RuntimeError),
    ("fmukit.table.RangeError", ValueError),
    ("cosim.engine.master.SimulationInterrupted", KeyboardInterrupt),
])
def test_each_keeps_its_builtin_base(name, builtin):
    cls = project_exceptions()[name]
    assert issubclass(cls, BASES) and issubclass(cls, builtin)
    assert issubclass(cls, Exception) == (builtin is not KeyboardInterrupt)


def test_the_check_finds_an_exception_outside(monkeypatch):
    from cosim.engine import model

    class Stray(ValueError):
        pass

    Stray.__module__ = model.__name__
    monkeypatch.setattr(model, "Stray", Stray, raising=False)
    found = project_exceptions()
    assert "cosim.engine.model.Stray" in found
    assert not issubclass(found["cosim.engine.model.Stray"], BikefmuError)
