"""The figures of a co-simulation run: ``plot_result(result, path)`` (the bicycle's lean,
steer, intercept and path) and ``plot_variables(result, names, path)`` (any recorded
variables against time, ``bikefmu plot``); every PNG of the project is written by
:func:`save_png`."""

from __future__ import annotations

import io
from pathlib import Path

from cosim.engine.files import write_atomic
from cosim.engine.results import Result


def _column(result: Result, *suffixes: str) -> str | None:
    for suffix in suffixes:
        for name in result.columns:
            if name.endswith("." + suffix):
                return name
    return None


def save_png(fig, path: str | Path) -> Path:
    """Write the matplotlib figure ``fig`` as a PNG (100 dpi) to ``path`` atomically
    (:func:`cosim.engine.files.write_atomic`: WriteError if it cannot be, the previous file
    kept); return the path."""
    png = io.BytesIO()
    fig.savefig(png, format="png", dpi=100)
    return write_atomic(path, [png.getvalue()])


def plot_result(result: Result, path: str | Path) -> Path:
    """PNG: lean, steer and intercept vs time, and the rear contact path (x, y), equal axes;
    written atomically (:func:`cosim.engine.files.write_atomic`: WriteError if it cannot be,
    the previous file kept)."""
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 7), layout="constrained")
    axes = fig.subplots(2, 2)
    t = result.data["time"]
    panels = [
        (axes[0, 0], ("theta",), "lean theta [rad]"),
        (axes[0, 1], ("delta", "steer_command"), "steer delta [rad]"),
        (axes[1, 0], ("intercept",), "intercept c0~ [rad]"),
    ]
    for ax, suffixes, label in panels:
        name = _column(result, *suffixes)
        if name is not None and len(t):
            ax.plot(t, result.data[name], lw=1.0, label=name)
            ax.legend(loc="best", fontsize=8)
        else:
            ax.text(0.5, 0.5, "not recorded", ha="center", va="center", transform=ax.transAxes)
        ax.set_xlabel("time [s]")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    ax = axes[1, 1]
    x, y = _column(result, "x"), _column(result, "y")
    if x is not None and y is not None and len(t):
        ax.plot(result.data[x], result.data[y], lw=1.0)
        ax.plot(result.data[x][:1], result.data[y][:1], "o", ms=4, label="start")
        ax.legend(loc="best", fontsize=8)
    else:
        ax.text(0.5, 0.5, "not recorded", ha="center", va="center", transform=ax.transAxes)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("rear contact path")
    ax.grid(True, alpha=0.3)
    title = f"{Path(result.scenario).stem}: {result.coupling}, h = {result.step!r} s"
    if result.stride > 1:
        title += f" (every {result.stride}th row)"
    if result.status != "ok":
        title += f" - {result.status}: {result.reason}"
    fig.suptitle(title[:160], fontsize=10)
    return save_png(fig, path)


def _unit_label(unit: str | None) -> str:
    return f"[{unit}]" if unit else "[no unit]"


def variables_figure(result: Result, names: list[str]):
    """A matplotlib Figure of the columns ``names`` of ``result`` against time (s): one axes
    per unit (in the order of first appearance; Integer and Boolean columns as steps), each
    labelled with its unit (``plant.theta [rad]`` for one variable, ``[rad]`` for several)
    and a legend of the variables' names.  ValueError naming the first name that is not a
    column (and the closest column), with the available ones, or if ``names`` is empty."""
    import difflib

    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    if not names:
        raise ValueError("no variable given; available: " + ", ".join(result.columns))
    for name in names:
        if name not in result.columns:
            close = difflib.get_close_matches(name, result.columns, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ValueError(f"no variable {name!r}{hint}; available: "
                             f"{', '.join(result.columns)}")
    groups: dict[str | None, list[str]] = {}
    for name in dict.fromkeys(names):
        groups.setdefault(result.unit_of(name), []).append(name)
    fig = Figure(figsize=(9, 2.2 + 2.3 * len(groups)), layout="constrained")
    axes = fig.subplots(len(groups), 1, sharex=True, squeeze=False)[:, 0]
    t = result.data["time"]
    for ax, (unit, group) in zip(axes, groups.items()):
        for name in group:
            steps = "steps-post" if result.type_of(name) != "Real" else "default"
            ax.plot(t, result.data[name], lw=1.0, drawstyle=steps, label=name)
        ax.set_ylabel(f"{group[0]} {_unit_label(unit)}" if len(group) == 1
                      else _unit_label(unit))
        ax.legend(loc="best", fontsize=8)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    title = f"{Path(result.scenario).stem}: {result.coupling}, h = {result.step!r} s"
    if result.status != "ok":
        title += f" - {result.status}: {result.reason}"
    fig.suptitle(title[:160], fontsize=10)
    return fig


def plot_variables(result: Result, names: list[str], path: str | Path) -> Path:
    """PNG of :func:`variables_figure` written atomically (WriteError if it cannot be, the
    previous file kept); return the path.  ValueError as :func:`variables_figure`."""
    return save_png(variables_figure(result, names), path)
