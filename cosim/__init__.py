"""Co-simulation of the bicycle's FMUs: what a script needs.

    from cosim import (load_scenario, plot_result, read_result, resolve_scenario, simulate,
                       write_csv)
    result = simulate(load_scenario(resolve_scenario("modified_straight"),
                                    {"experiment.stop": 5.0}))
    write_csv(result, "run.csv"); plot_result(result, "run.png")  # and run.json, the sidecar
    again = read_result("run.csv")  # the same Result, from run.csv and run.json

:func:`load_scenario` knows the project's component types (``type = "plant"`` etc., the FMUs
built on first use) and :func:`simulate` warns (:class:`RateLimitWarning`) when a plant's
steer servo spent most of the run at its rate limit; the generic master is
:mod:`cosim.engine`.  Sweeps, Monte-Carlo studies
and the latency study, on a Dask cluster (:func:`connect`): :func:`run_grid`,
:func:`load_study` / :func:`run_study`, :func:`latency_sweep` (:mod:`cosim.studies`); export to
other engines: :func:`write_ssp`, :func:`write_osp`.

The names are imported on first use (``cosim.simulate`` imports :mod:`cosim.engine`), so that
``import cosim`` and ``bikefmu --help`` stay fast.
"""

from __future__ import annotations

import importlib

#: public name -> the module that defines it
_EXPORTS = {
    **dict.fromkeys(("Result", "ResultFileError", "Scenario", "ScenarioError",
                     "SimulationInterrupted", "loop_latencies", "read_result", "write_csv"),
                    "cosim.engine"),
    **dict.fromkeys(("ExportWarning", "write_osp", "write_ssp"), "cosim.export"),
    "plot_result": "cosim.plot",
    **dict.fromkeys(("COMPONENT_TYPES", "load_scenario", "load_scenario_text", "project_fmu",
                     "resolve_scenario", "shipped_scenarios", "simulate"), "cosim.project"),
    "RateLimitWarning": "cosim.rate_limit",
    **dict.fromkeys(("connect", "latency_sweep", "load_study", "metrics", "resolve_study",
                     "run_grid", "run_study", "shipped_studies", "write_rows_csv"),
                    "cosim.studies"),
}

__all__ = list(_EXPORTS)


def __getattr__(name: str):
    """The public name ``name``, imported from its module on first use."""
    if name not in _EXPORTS:
        raise AttributeError(f"module 'cosim' has no attribute {name!r}")
    value = getattr(importlib.import_module(_EXPORTS[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
