"""The Whipple bicycle: parameters, nonlinear equations of motion, reduced systems, stability
analysis, the plant FMUs and the Modelica export.

    from fmu_plant import Bicycle, get_parameters, critical_speed
    bike = Bicycle(get_parameters("benchmark"))
    critical_speed(bike, c1=-4.0).omega_c            # rad/s

The modules ``hopf`` (Hopf bifurcation of the modified law) and ``sensitivity`` (of the
critical speed to parameter errors) hold the functions of the same names.
Signs: lean positive right, steer positive left, z up; SI units (rad, rad/s, m, kg, N m).
"""

from .analysis import hopf, sensitivity
from .analysis.hopf import limit_cycle
from .analysis.servo import SteerServo
from .analysis.stability import (
    critical_speed,
    drift,
    equilibria,
    equilibria_modified,
    region_map,
    self_stable,
)
from .analysis.systems import FullSystem, LinearLawSystem, ModifiedLawSystem
from .fmu.build import build_plant_fmu
from .fmu.modelica import export_modelica
from .fmu.plant import Inputs, Plant, Sensor
from .fmu.variables import TABLE as VARIABLES
from .model.linear import LinearModel, linearise
from .model.params import (
    BicycleParameters,
    ParameterError,
    benchmark,
    from_meijaard,
    get_parameters,
    load,
    paper,
    save,
)
from .model.whipple import Bicycle, PitchError

__all__ = [
    "VARIABLES", "Bicycle", "BicycleParameters", "FullSystem", "Inputs", "LinearLawSystem",
    "LinearModel", "ModifiedLawSystem", "ParameterError", "PitchError", "Plant", "Sensor", "SteerServo",
    "benchmark", "build_plant_fmu", "critical_speed", "drift", "equilibria",
    "equilibria_modified", "export_modelica", "from_meijaard", "get_parameters", "hopf",
    "limit_cycle", "linearise", "load", "paper", "region_map", "save", "self_stable",
    "sensitivity",
]
