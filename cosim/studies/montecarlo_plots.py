"""Figures of Monte-Carlo studies (PNG, matplotlib's Agg backend).

* :func:`probability_plot`: the probability of each outcome class against the plot's grid key
  with its Wilson 95 % band, one panel per combination of the other grid keys;
* :func:`histogram_plot`: a histogram of one numeric run column, one curve per combination of
  the grid keys other than the plot's key (all its values pooled);
* :func:`critical_speed_histogram` and :func:`critical_speed_gains`: the sampled omega_c at one
  gain against the first-order range, and the sampled extremes against |c1|.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cosim.plot import save_png
from cosim.studies.outcomes import CLASSES

_COLOURS = {"straight": "tab:green", "circle": "tab:blue", "weave": "tab:orange",
            "fell": "tab:red", "failed": "tab:gray"}


def _figure(size):
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.figure import Figure
    return Figure(figsize=size, layout="constrained")


def _label(key: str) -> str:
    return key.rsplit(".", 1)[-1]


def _panels(rows: Sequence[Mapping[str, Any]], keys: Sequence[str]) -> dict[tuple, list]:
    groups: dict[tuple, list] = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in keys), []).append(r)
    return groups


def _title(keys: Sequence[str], values: tuple) -> str:
    return ", ".join(f"{_label(k)} = {v}" for k, v in zip(keys, values))


def _save(fig, path: str | os.PathLike) -> Path:
    return save_png(fig, path)


def probability_plot(summary: Sequence[Mapping[str, Any]], grid_keys: Sequence[str], x: str,
                     path: str | os.PathLike, title: str = "") -> Path:
    """PNG: p(class) against ``x`` with Wilson bands; classes never observed are left out."""
    others = [k for k in grid_keys if k != x]
    panels = _panels(summary, others)
    fig = _figure((5.0 * len(panels) + 1.0, 4.2))
    axes = np.atleast_1d(fig.subplots(1, len(panels), sharey=True, squeeze=False)[0])
    seen = [c for c in CLASSES if any(r[f"p_{c}"] > 0 for r in summary)]
    for ax, (values, rows) in zip(axes, panels.items()):
        rows = sorted(rows, key=lambda r: r[x])
        xs = [r[x] for r in rows]
        for c in seen:
            p = [r[f"p_{c}"] for r in rows]
            ax.fill_between(xs, [r[f"p_{c}_low"] for r in rows],
                            [r[f"p_{c}_high"] for r in rows], color=_COLOURS[c], alpha=0.2,
                            lw=0)
            ax.plot(xs, p, "o-", color=_COLOURS[c], label=c)
        ax.set_xlabel(_label(x))
        ax.set_ylim(-0.02, 1.02)
        ax.grid(True, alpha=0.3)
        runs = {r["runs"] for r in rows}
        ax.set_title(f"{_title(others, values)}  (n = {', '.join(map(str, sorted(runs)))} "
                     "per point)" if others else f"n = {', '.join(map(str, sorted(runs)))} "
                     "per point", fontsize=9)
    axes[0].set_ylabel("probability (Wilson 95 % band)")
    axes[0].legend(fontsize=8, loc="best")
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def histogram_plot(rows: Sequence[Mapping[str, Any]], grid_keys: Sequence[str], x: str | None,
                   metric: str, path: str | os.PathLike, title: str = "",
                   bins: int = 40) -> Path:
    """PNG: histogram of the run column ``metric`` (finite values), one curve per combination
    of the grid keys other than ``x``."""
    others = [k for k in grid_keys if k != x]
    groups = _panels(rows, others)
    values = np.array([r[metric] for r in rows], dtype=float)
    finite = values[np.isfinite(values)]
    edges = np.histogram_bin_edges(finite if len(finite) else [0.0, 1.0], bins=bins)
    fig = _figure((7.0, 4.2))
    ax = fig.subplots()
    for key, members in groups.items():
        v = np.array([m[metric] for m in members], dtype=float)
        ax.hist(v[np.isfinite(v)], bins=edges, histtype="step", lw=1.5,
                label=_title(others, key) or metric)
    ax.set_xlabel(metric)
    ax.set_ylabel("runs")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title or metric, fontsize=9)
    return _save(fig, path)


def critical_speed_histogram(study, index: int, path: str | os.PathLike,
                             title: str = "") -> Path:
    """PNG: histogram of the sampled omega_c at gain study.c1[index] with the nominal value
    and the first-order range omega_c (1 -+ bound)."""
    w = study.omega_c[index]
    w0, g = study.nominal[index], study.bound[index]
    fig = _figure((7.0, 4.2))
    ax = fig.subplots()
    ax.hist(w[np.isfinite(w)], bins=60, color="tab:blue", alpha=0.7,
            label=f"exact omega_c, {len(w)} samples")
    ax.axvline(w0, color="k", lw=1.2, label=f"nominal {w0:.3f} rad/s")
    if np.isfinite(g):
        for edge in (w0 * (1 - g), w0 * (1 + g)):
            ax.axvline(edge, color="tab:red", ls="--", lw=1.2)
        ax.plot([], [], color="tab:red", ls="--",
                label=f"first-order bound +-{g:.4f}: [{w0 * (1 - g):.3f}, {w0 * (1 + g):.3f}]")
    ax.set_xlabel("critical speed omega_c [rad/s]")
    ax.set_ylabel("samples")
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    ax.set_title(title or f"c1 = {study.c1[index]:g}", fontsize=9)
    return _save(fig, path)


def critical_speed_gains(study, path: str | os.PathLike, title: str = "") -> Path:
    """PNG: against |c1|, the relative deviation omega_c / omega_c0 - 1 of the sampled
    extremes, of the 1 % / 99 % quantiles and of the box vertices' extremes, and the
    first-order bound -+ bound."""
    order = np.argsort(np.abs(study.c1))
    c1 = np.abs(study.c1)[order]
    rel = study.omega_c[order] / study.nominal[order, None] - 1.0
    fig = _figure((7.0, 4.2))
    ax = fig.subplots()
    ax.fill_between(c1, -study.bound[order], study.bound[order], color="tab:red", alpha=0.15,
                    label="first-order bound")
    ax.plot(c1, np.nanmax(rel, axis=1), "k^-", ms=4, label="sampled max / min")
    ax.plot(c1, np.nanmin(rel, axis=1), "kv-", ms=4)
    ax.plot(c1, np.nanquantile(rel, 0.99, axis=1), "--", color="tab:blue",
            label="1 % / 99 % quantiles")
    ax.plot(c1, np.nanquantile(rel, 0.01, axis=1), "--", color="tab:blue")
    if study.corners.size:
        corners = study.corners[order] / study.nominal[order, None] - 1.0
        ax.plot(c1, corners.max(axis=1), ":", color="tab:red", label="box vertices max / min")
        ax.plot(c1, corners.min(axis=1), ":", color="tab:red")
    ax.set_xlabel("|c1| [rad/rad]")
    ax.set_ylabel("omega_c / omega_c(nominal) - 1")
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    ax.set_title(title or "critical speed: sampled against first-order", fontsize=9)
    return _save(fig, path)
