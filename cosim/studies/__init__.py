"""Studies of the bicycle loop over many co-simulation runs: metrics of a run, the engine that
runs jobs on a Dask cluster, grids of overrides, Monte-Carlo studies and their outcome
classes, the latency study against the sampled-data theory, their figures."""

from cosim.studies.cluster import connect, local_client
from cosim.studies.distributed import DaskEngine, SweepInterrupted, SweepRun, run_jobs
from cosim.studies.growth import GrowthRate, classify, envelope_growth_rate
from cosim.studies.jobs import Evaluation, Job, run_one
from cosim.studies.latency import (
    Loop,
    critical_delays,
    default_delays,
    default_grid,
    default_perturbation,
    default_steps,
    equilibrium,
    equilibrium_lean,
    equilibrium_start,
    implicit_delay_steps,
    latency_sweep,
    loop_parameters,
    measured_lean_connection,
    near_boundary,
    prediction_grid,
)
from cosim.studies.metrics import METRICS, NUMERIC_METRICS, failed_row, metrics
from cosim.studies.montecarlo import (
    Study,
    StudyError,
    load_study,
    resolve_study,
    run_study,
    shipped_studies,
    summarise,
    wilson,
)
from cosim.studies.outcomes import Outcomes
from cosim.studies.plots import critical_delay_plot, grid_matrix, heatmap, latency_plot
from cosim.studies.rows import write_rows_csv
from cosim.studies.runner import Executor, combinations, run_grid

__all__ = [
    "METRICS", "NUMERIC_METRICS", "DaskEngine", "Evaluation", "Executor", "GrowthRate", "Job",
    "Loop", "Outcomes", "Study", "StudyError", "SweepInterrupted", "SweepRun", "classify",
    "combinations", "connect", "critical_delay_plot", "critical_delays", "default_delays",
    "default_grid", "default_perturbation", "default_steps", "envelope_growth_rate", "equilibrium",
    "equilibrium_lean", "equilibrium_start", "failed_row", "grid_matrix", "heatmap",
    "implicit_delay_steps", "latency_plot", "latency_sweep", "load_study", "local_client",
    "loop_parameters", "measured_lean_connection", "metrics", "near_boundary", "prediction_grid",
    "resolve_study", "run_grid", "run_jobs", "run_one", "run_study", "shipped_studies",
    "summarise", "wilson", "write_rows_csv",
]
