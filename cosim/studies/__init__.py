"""Studies of the bicycle loop over many co-simulation runs: metrics of a run, grids of
overrides run in parallel, the latency study against the sampled-data theory, their figures."""

from cosim.studies.latency import (
    critical_delays,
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
from cosim.studies.metrics import METRICS, NUMERIC_METRICS, classify, failed_row, metrics
from cosim.studies.plots import critical_delay_plot, grid_matrix, heatmap, latency_plot
from cosim.studies.runner import (
    Executor,
    Job,
    ProcessPool,
    combinations,
    run_grid,
    run_one,
    write_rows_csv,
)

__all__ = [
    "METRICS", "NUMERIC_METRICS", "Executor", "Job", "ProcessPool", "classify", "combinations",
    "critical_delay_plot", "critical_delays", "equilibrium", "equilibrium_lean",
    "equilibrium_start", "failed_row", "grid_matrix", "heatmap", "implicit_delay_steps",
    "latency_plot", "latency_sweep", "loop_parameters", "measured_lean_connection", "metrics",
    "near_boundary", "prediction_grid", "run_grid", "run_one", "write_rows_csv",
]
