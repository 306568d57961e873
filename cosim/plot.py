"""The figure of a co-simulation run of the bicycle: ``plot_result(result, path)``; every PNG
of the project is written by :func:`save_png`."""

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
