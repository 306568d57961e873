"""A generic fixed-step FMI 2.0 co-simulation master on FMPy.

It knows nothing of the FMUs it runs: a scenario (:mod:`cosim.engine.loading`) names FMU files,
or component types resolved by the mapping given to :func:`load_scenario`.  It imports only
FMPy, numpy and the standard library.
"""

from cosim.engine.components import ComponentTypes, FmuResolver, read_variables
from cosim.engine.files import WriteError
from cosim.engine.graph import loop_latencies
from cosim.engine.loading import load_scenario, load_scenario_text
from cosim.engine.master import LOOPS, LoopError, SimulationInterrupted, simulate
from cosim.engine.model import COUPLINGS, Component, Connection, Scenario, ScenarioError
from cosim.engine.resultfile import ResultFileError, read_result, write_csv
from cosim.engine.results import Result, make_data
from cosim.engine.storage import LargeRunWarning
from cosim.engine.unpack import cache_dir, unpacked

__all__ = [
    "COUPLINGS", "LOOPS", "Component", "ComponentTypes", "Connection", "FmuResolver",
    "LargeRunWarning", "LoopError", "Result", "ResultFileError", "Scenario", "ScenarioError",
    "SimulationInterrupted", "WriteError", "cache_dir", "load_scenario", "load_scenario_text",
    "loop_latencies", "make_data", "read_result", "read_variables", "simulate",
    "unpacked", "write_csv",
]
