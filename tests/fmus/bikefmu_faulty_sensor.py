"""A faulty sensor FMU for the tests of the NaN failure path (built by tests/test_cosim_nan.py).

Output ``y`` = input ``u`` (direct feedthrough) until the time after a step reaches the
parameter ``nan_time`` (s); from then on ``y`` is NaN, as a sensor that breaks down mid-run.
"""

import math

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real


class FaultySensor(Fmi2Slave):
    """y = u before nan_time, NaN from nan_time on."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.nan_time = 1e300  # never
        self.time = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input,
                                    variability=Fmi2Variability.continuous))
        self.register_variable(Real("y", causality=Fmi2Causality.output,
                                    variability=Fmi2Variability.continuous,
                                    initial=Fmi2Initial.exact, getter=self._y))
        self.register_variable(Real("nan_time", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed))

    def _y(self):
        return math.nan if self.time >= self.nan_time else self.u

    def do_step(self, current_time, step_size):
        self.time = current_time + step_size
        return True
