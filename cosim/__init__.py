"""Co-simulation of the bicycle's FMUs: what a script needs.

    from cosim import load_scenario, resolve_scenario, simulate, write_csv, plot_result
    result = simulate(load_scenario(resolve_scenario("modified_straight"),
                                    {"experiment.stop": 5.0}))
    write_csv(result, "run.csv"); plot_result(result, "run.png")

:func:`load_scenario` knows the project's component types (``type = "plant"`` etc., the FMUs
built on first use); the generic master is :mod:`cosim.engine`.  Sweeps, Monte-Carlo studies
and the latency study, on a Dask cluster (:func:`connect`): :func:`run_grid`,
:func:`load_study` / :func:`run_study`, :func:`latency_sweep` (:mod:`cosim.studies`); export to
other engines: :func:`write_ssp`, :func:`write_osp`.
"""

from cosim.engine import (
    Result,
    Scenario,
    ScenarioError,
    SimulationInterrupted,
    loop_latencies,
    simulate,
    write_csv,
)
from cosim.export import ExportWarning, write_osp, write_ssp
from cosim.plot import plot_result
from cosim.project import (
    COMPONENT_TYPES,
    load_scenario,
    load_scenario_text,
    project_fmu,
    resolve_scenario,
    shipped_scenarios,
)
from cosim.studies import (
    connect,
    latency_sweep,
    load_study,
    metrics,
    resolve_study,
    run_grid,
    run_study,
    shipped_studies,
    write_rows_csv,
)

__all__ = [
    "COMPONENT_TYPES",
    "ExportWarning",
    "Result",
    "Scenario",
    "ScenarioError",
    "SimulationInterrupted",
    "connect",
    "latency_sweep",
    "load_scenario",
    "load_scenario_text",
    "load_study",
    "loop_latencies",
    "metrics",
    "plot_result",
    "project_fmu",
    "resolve_scenario",
    "resolve_study",
    "run_grid",
    "run_study",
    "shipped_scenarios",
    "shipped_studies",
    "simulate",
    "write_csv",
    "write_osp",
    "write_rows_csv",
    "write_ssp",
]
