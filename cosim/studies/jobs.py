"""Jobs of sweeps and studies and the row of one run.

A job (:class:`Job`) is one run of a sweep's scenario: its index (the row order), overrides
({dotted scenario key: value}, see :func:`cosim.engine.loading.load_scenario`), the reference
lean of its metrics and the cells that lead its row.  A run's row is the metrics of
:func:`cosim.studies.metrics.metrics` and the cells of an optional :class:`Evaluation`; a run
never raises: a scenario that does not load, an exception, a failure or a fall is a row with
status "failed" and its reason.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

from cosim.studies.metrics import failed_row, metrics


@dataclass(frozen=True)
class Job:
    """One run: its index (the row order), scenario overrides, the lean (rad) the metrics'
    envelope is measured about, and the cells that lead its row."""

    index: int
    overrides: Mapping[str, Any]
    reference: float = 0.0
    columns: Mapping[str, Any] = field(default_factory=dict)


class Evaluation(Protocol):
    """Extra cells of a row: ``columns`` names them; the call gets the loaded scenario, the
    Result and the metrics; ``failed`` gives them for a run that raised."""

    columns: tuple[str, ...]

    def __call__(self, scenario, result, metrics: dict[str, Any]) -> dict[str, Any]: ...

    def failed(self, metrics: dict[str, Any]) -> dict[str, Any]: ...


def failure(reason: str, evaluate: Evaluation | None = None) -> dict[str, Any]:
    """The row of a failed run: :func:`~cosim.studies.metrics.failed_row` and the
    evaluation's cells for it."""
    row = failed_row(reason)
    if evaluate is not None:
        row.update(evaluate.failed(row))
    return row


def not_run(reason: str, evaluate: Evaluation | None = None) -> dict[str, Any]:
    """The row of a run that never ran (its cluster went away): :func:`failure`'s cells with
    status and (with an Evaluation) outcome "not run"."""
    row = failure(reason, evaluate)
    row["status"] = "not run"
    if "outcome" in row:
        row["outcome"] = "not run"
    return row


def run_row(load: Callable[[], Any], reference: float = 0.0, simulate: Callable | None = None,
            evaluate: Evaluation | None = None,
            reraise: tuple[type[BaseException], ...] = ()) -> dict[str, Any]:
    """The row of the scenario ``load()`` returns, simulated by ``simulate`` (default
    :func:`cosim.engine.master.simulate`); ``reference`` goes to
    :func:`~cosim.studies.metrics.metrics`.  Raises only KeyboardInterrupt and ``reraise``."""
    try:
        if simulate is None:
            from cosim.engine.master import simulate
        scenario = load()
        result = simulate(scenario)
        row = metrics(result, reference)
        if evaluate is not None:
            row.update(evaluate(scenario, result, row))
        return row
    except (KeyboardInterrupt, *reraise):
        raise
    except BaseException as exc:  # noqa: BLE001 - every failure becomes a row
        return failure(f"{type(exc).__name__}: {exc}", evaluate)


def run_one(scenario_path: str, overrides: dict[str, Any], reference: float = 0.0,
            simulate: Callable | None = None) -> dict[str, Any]:
    """Load ``scenario_path`` with ``overrides`` (:func:`cosim.project.load_scenario`),
    simulate it and return its metrics (:func:`run_row`), in this process."""
    from cosim.project import load_scenario
    return run_row(lambda: load_scenario(scenario_path, overrides), reference, simulate)
