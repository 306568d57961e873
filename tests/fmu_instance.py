"""A low-level FMU instance for the FMU tests: FMPy's FMU2Slave with captured log messages."""

from __future__ import annotations

from fmpy import extract, instantiate_fmu, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2Fatal


class FmuInstance:
    """An instantiated co-simulation FMU; ``messages`` holds (status, text) of its log."""

    def __init__(self, path, name="instance", unzipdir=None):
        self.md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.types = {v.name: v.type for v in self.md.modelVariables}
        #: {Enumeration variable: {item name: value}}
        self.items = {v.name: {item.name: int(item.value) for item in v.declaredType.items}
                      for v in self.md.modelVariables if v.type == "Enumeration"}
        self.messages: list[tuple[int, str]] = []
        self.fatal = False
        self.unzipdir = unzipdir or extract(str(path))
        self.fmu = instantiate_fmu(self.unzipdir, self.md, fmi_type="CoSimulation",
                                   debug_logging=True, logger=self._log)
        self.fmu.instanceName = name

    def _log(self, _env, _name, status, _category, message):
        self.messages.append((status, message.decode("utf-8")))

    def _set(self, name, value):
        kind = self.types[name]
        if kind == "String":
            self.fmu.setString([self.vr[name]], [value])
        elif kind == "Integer":
            self.fmu.setInteger([self.vr[name]], [int(value)])
        elif kind == "Enumeration":  # an item name or a value
            value = self.items[name].get(value, value)
            self.fmu.setInteger([self.vr[name]], [int(value)])
        else:
            self.fmu.setReal([self.vr[name]], [float(value)])

    def init(self, params=None, inputs=None, start=0.0):
        """Set up at ``start``, set parameters and inputs in initialization mode, exit it."""
        self.fmu.setupExperiment(startTime=start)
        self.fmu.enterInitializationMode()
        for k, v in {**(params or {}), **(inputs or {})}.items():
            self._set(k, v)
        try:
            self.fmu.exitInitializationMode()
        except FMICallException as exc:
            # pythonfmu destroys the Python object on fmi2Fatal: any later call but
            # fmi2FreeInstance (even fmi2Terminate) would crash the process
            self.fatal = exc.status == fmi2Fatal
            raise
        return self

    def set(self, **values):
        for k, v in values.items():
            self._set(k, v)

    def get(self, *names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def step(self, t, h):
        self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)

    def free(self):
        if not self.fatal:
            self.fmu.terminate()
        self.fmu.freeInstance()


def fmi_start_values(path, values: dict) -> dict:
    """``values`` for FMPy's ``simulate_fmu`` (which sets an Enumeration with fmi2SetInteger):
    every Enumeration given by an item name replaced by the item's value, from the FMU's
    modelDescription.xml; the other values unchanged."""
    items = {v.name: {item.name: int(item.value) for item in v.declaredType.items}
             for v in read_model_description(str(path)).modelVariables
             if v.type == "Enumeration"}
    return {name: items[name].get(value, value) if name in items else value
            for name, value in values.items()}
