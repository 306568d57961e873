"""A probe FMU for the tests of the master's loops (built by tests/test_compiled_loop.py and
tests/test_master_failures.py): Real, Integer and Boolean variables, and faults on demand.

* ``y`` = input ``u`` (direct feedthrough) until the time after a step reaches
  ``fault_time`` (s); from then on ``y`` = ``fault_value``, or NaN if ``fault`` is 1, inf if
  it is 2.
* ``steps`` (Integer) counts the doSteps; ``broken`` (Boolean) is true from ``fault_time`` on;
  ``echo`` = ``ticks`` + 0.5 ``flag`` (direct feedthrough of the Integer and Boolean inputs).
* From ``error_time`` on, reading ``y`` fails (fmi2GetReal returns an error); a doStep from
  ``step_error_time`` on fails (fmi2Discard).
"""

import ctypes

from pythonfmu import (
    Boolean,
    Fmi2Causality,
    Fmi2Initial,
    Fmi2Slave,
    Fmi2Variability,
    Integer,
    Real,
)
from pythonfmu.enums import Fmi2Status

#: fault -> the faulty value of y (None: fault_value)
FAULTS = {1: float("nan"), 2: float("inf")}

NEVER = 1e300


class Probe(Fmi2Slave):
    """Module docstring."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.ticks = 0
        self.flag = False
        self.steps = 0
        self.fault_time = NEVER
        self.fault_value = 0.0
        self.fault = 0
        self.error_time = NEVER
        self.step_error_time = NEVER
        self.time = 0.0
        continuous, fixed = Fmi2Variability.continuous, Fmi2Variability.fixed
        inputs, outputs = Fmi2Causality.input, Fmi2Causality.output
        self.register_variable(Real("u", causality=inputs, variability=continuous))
        discrete = Fmi2Variability.discrete
        self.register_variable(Integer("ticks", causality=inputs, variability=discrete))
        self.register_variable(Boolean("flag", causality=inputs, variability=discrete))
        self.register_variable(Real("y", causality=outputs, variability=continuous,
                                    initial=Fmi2Initial.exact, getter=self._y))
        self.register_variable(Integer("steps", causality=outputs, variability=discrete))
        self.register_variable(Boolean("broken", causality=outputs, variability=discrete,
                                       getter=lambda: self.time >= self.fault_time))
        self.register_variable(Real("echo", causality=outputs, variability=continuous,
                                    initial=Fmi2Initial.exact,
                                    getter=lambda: self.ticks + 0.5 * bool(self.flag)))
        self.register_variable(Integer("fault", causality=Fmi2Causality.parameter,
                                       variability=fixed))
        for name in ("fault_time", "fault_value", "error_time", "step_error_time"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=fixed))

    def _y(self):
        if self.time >= self.error_time:
            # pythonfmu 0.7.0 releases these once too often on an exception (see
            # balance_exception_cleanup in fmukit/slave.py)
            for obj in (self, type(self), self.log_queue):
                ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))
            raise RuntimeError(f"y cannot be read at t = {self.time!r}")
        if self.time < self.fault_time:
            return self.u
        return FAULTS.get(self.fault, self.fault_value)

    def do_step(self, current_time, step_size):
        if current_time >= self.step_error_time:
            self.log(f"doStep refused at t = {current_time!r}", status=Fmi2Status.discard)
            return False
        self.time = current_time + step_size
        self.steps += 1
        return True
