"""Figures of sweeps: heat maps of a metric over a 2-D grid, the latency map against the
sampled-data prediction, the predicted critical delay against the rear-wheel speed (PNG).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cosim.plot import save_png
from cosim.studies.latency import fine_prediction
from cosim.studies.rows import columns_of


def _sorted_values(values) -> list:
    uniq = list(dict.fromkeys(values))
    try:
        return sorted(uniq)
    except TypeError:
        return uniq


def grid_matrix(rows: Sequence[Mapping[str, Any]], key_x: str, key_y: str, metric: str):
    """(xs, ys, Z) with Z[i_y, i_x] the metric at (xs[i_x], ys[i_y]) (NaN where missing).

    Raises ValueError if a key is missing or two rows fall on the same cell (a grid of more
    than two keys)."""
    for key in (key_x, key_y, metric):
        if rows and key not in rows[0]:
            raise ValueError(f"no column {key!r} in the rows (columns: "
                             f"{', '.join(columns_of(rows))})")
    xs = _sorted_values(r[key_x] for r in rows)
    ys = _sorted_values(r[key_y] for r in rows)
    Z = np.full((len(ys), len(xs)), np.nan)
    seen = set()
    for r in rows:
        i, j = ys.index(r[key_y]), xs.index(r[key_x])
        if (i, j) in seen:
            raise ValueError(f"two rows at {key_x} = {r[key_x]!r}, {key_y} = {r[key_y]!r}: a "
                             "heat map needs a 2-D grid")
        seen.add((i, j))
        v = r[metric]
        Z[i, j] = float(v) if isinstance(v, (int, float, np.number)) and v is not None else np.nan
    return xs, ys, Z


def heatmap(rows: Sequence[Mapping[str, Any]], key_x: str, key_y: str, metric: str,
            path: str | os.PathLike, title: str | None = None) -> Path:
    """PNG heat map of ``metric`` over the 2-D grid (key_x, key_y); failed runs hatched,
    every cell annotated with its value."""
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    xs, ys, Z = grid_matrix(rows, key_x, key_y, metric)
    failed = np.zeros_like(Z, dtype=bool)
    for r in rows:
        if r.get("status", "ok") != "ok":
            failed[ys.index(r[key_y]), xs.index(r[key_x])] = True
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(max(5.0, 0.9 * len(xs) + 3.0), max(4.0, 0.6 * len(ys) + 2.5)),
                 layout="constrained")
    ax = fig.subplots()
    masked = np.ma.masked_invalid(Z)
    im = ax.imshow(masked, origin="lower", aspect="auto", cmap="viridis",
                   extent=(-0.5, len(xs) - 0.5, -0.5, len(ys) - 0.5))
    fig.colorbar(im, ax=ax, label=metric)
    for i in range(len(ys)):
        for j in range(len(xs)):
            text = "nan" if not np.isfinite(Z[i, j]) else f"{Z[i, j]:.3g}"
            if failed[i, j]:
                text += "\nfailed"
                ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False,
                                                          hatch="//", edgecolor="red", lw=0))
            ax.text(j, i, text, ha="center", va="center", fontsize=7, color="white"
                    if np.isfinite(Z[i, j]) else "black")
    ax.set_xticks(range(len(xs)), [str(x) for x in xs])
    ax.set_yticks(range(len(ys)), [str(y) for y in ys])
    ax.set_xlabel(key_x)
    ax.set_ylabel(key_y)
    ax.set_title(title or metric, fontsize=10)
    return save_png(fig, path)


def latency_plot(rows: Sequence[Mapping[str, Any]], info: Mapping[str, Any],
                 path: str | os.PathLike, title: str = "", n_fine: int = 41) -> Path:
    """PNG: the co-simulation's classification of each (delay, step) cell as markers (stable:
    green circle, unstable: red cross, undecided or failed: grey square; a black ring where it
    disagrees with the prediction)
    over the predicted stable region (shaded) and its boundary rho = 1 (black contour,
    computed on a finer grid)."""
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    params = info["params"]
    extra = info["extra_delay_steps"]
    steps = sorted({r["step"] for r in rows})
    delays = sorted({r["delay"] for r in rows})
    d_hi = max(delays) if max(delays) > 0 else max(steps)
    fine_d = np.linspace(0.0, d_hi * 1.05, 4 * n_fine)
    pad = 0.05 * (max(steps) - min(steps)) if len(steps) > 1 else 0.1 * steps[0]
    fine_h = (np.linspace(min(steps) - pad, max(steps) + pad, n_fine) if len(steps) > 1
              else np.array(steps))
    rho = fine_prediction(params, fine_h, fine_d,
                          [extra[min(extra, key=lambda s: abs(s - h))] for h in fine_h])
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(8, 5.5), layout="constrained")
    ax = fig.subplots()
    if len(fine_h) > 1:
        ms = 1e3 * fine_h
        ax.contourf(fine_d, ms, (rho < 1.0).astype(float), levels=[0.5, 1.5],
                    colors=["#d8f0d8"])
        ax.contour(fine_d, ms, rho, levels=[1.0], colors="k", linewidths=1.2)
    else:
        crossing = np.nonzero(np.diff((rho[0] < 1.0).astype(int)))[0]
        for c in crossing:
            ax.axvline(0.5 * (fine_d[c] + fine_d[c + 1]), color="k", lw=1.2)
    for r in rows:
        x, y = r["delay"], 1e3 * r["step"]
        if r["observed"] == "stable":
            ax.plot(x, y, "o", color="tab:green", ms=8)
        elif r["observed"] == "unstable":
            ax.plot(x, y, "x", color="tab:red", ms=9, mew=2)
        else:  # undecided or failed
            ax.plot(x, y, "s", color="tab:gray", ms=7)
        if not r["agree"]:
            ax.plot(x, y, "o", mfc="none", mec="k", ms=15, mew=1.2)
    handles = [Line2D([], [], marker="o", ls="", color="tab:green", label="co-sim stable"),
               Line2D([], [], marker="x", ls="", color="tab:red", mew=2,
                      label="co-sim unstable"),
               Line2D([], [], marker="s", ls="", color="tab:gray",
                      label="co-sim undecided or failed"),
               Line2D([], [], marker="o", ls="", mfc="none", mec="k", ms=12,
                      label="disagrees with theory"),
               Line2D([], [], color="k", label="predicted boundary rho = 1")]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    ax.set_ylim(1e3 * (min(steps) - pad), 1e3 * (max(steps) + pad))
    ax.set_xlim(-0.05 * d_hi, 1.05 * d_hi)
    ax.set_xlabel("delay of theta_measured connection [s]")
    ax.set_ylabel("communication step h [ms]")
    law, servo = params.law, params.servo
    sub = (f"law {law.law}, c1 = {law.c1:g}, omega0 = {law.omega0:g} rad/s, "
           f"wn = {servo.wn:g}, zeta = {servo.zeta:g}, drift = {params.drift:g} rad")
    ax.set_title(f"{title}\n{sub}" if title else sub, fontsize=9)
    ax.grid(True, alpha=0.3)
    return save_png(fig, path)


def critical_delay_plot(omegas: Sequence[float], curves: Mapping[float, np.ndarray],
                        path: str | os.PathLike, title: str = "") -> Path:
    """PNG: predicted critical delay (s) against omega0 (rad/s), one curve per step h."""
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(7, 4.5), layout="constrained")
    ax = fig.subplots()
    for h, tau in curves.items():
        ax.plot(omegas, np.where(np.isfinite(tau), tau, np.nan), "o-", ms=4,
                label=f"h = {1e3 * h:g} ms")
    ax.set_xlabel("rear-wheel speed omega0 [rad/s]")
    ax.set_ylabel("critical delay [s]")
    ax.set_title(title or "sampled-data prediction: largest stable delay", fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return save_png(fig, path)
