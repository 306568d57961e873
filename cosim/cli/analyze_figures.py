"""The figures of ``bikefmu analyze ... --plot FILE.png`` (matplotlib, Agg backend)."""

from __future__ import annotations

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _savefig(fig, path):
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    _pyplot().close(fig)


def critical_speed(result, c1: float, path) -> None:
    """omega_c (rad/s) against c1 from ``result`` (stability.critical_speed) with the point
    at ``c1`` marked."""
    plt = _pyplot()
    gains = np.linspace(min(-20.0, 2 * c1), -0.2, 400)
    om2 = result.a - result.b / gains
    fig, ax = plt.subplots()
    ax.plot(gains, np.sqrt(np.where(om2 > 0, om2, np.nan)))
    ax.plot([c1], [result.omega_c], "o")
    ax.set_xlabel("c1 (rad/rad)")
    ax.set_ylabel("omega_c (rad/s)")
    ax.set_title("critical rear-wheel speed, omega_c^2 = a - b / c1")
    _savefig(fig, path)


def eigenvalues(model, path) -> None:
    """Real parts and |imaginary parts| of the upright eigenvalues of ``model`` (the linear
    bicycle) for speeds 0..10 m/s, with the weave and capsize speeds."""
    plt = _pyplot()
    v = np.linspace(0.0, 10.0, 501)
    ev = np.array([model.eigenvalues(s) for s in v])
    fig, ax = plt.subplots()
    ax.plot(v, ev.real, "k.", ms=2)
    ax.plot(v, np.abs(ev.imag), "b.", ms=1)
    ax.plot([], [], "k.", label="Re(lambda)")
    ax.plot([], [], "b.", label="|Im(lambda)|")
    try:
        v_w, v_c = model.self_stable_speeds()
        ax.axvline(v_w, color="g", ls="--", label=f"weave {v_w:.3f} m/s")
        ax.axvline(v_c, color="r", ls="--", label=f"capsize {v_c:.3f} m/s")
    except ValueError:
        pass
    ax.axhline(0.0, color="gray", lw=0.5)
    ax.set_ylim(-10, 10)
    ax.set_xlabel("forward speed v = R_r omega (m/s)")
    ax.set_ylabel("eigenvalues (1/s)")
    ax.legend()
    _savefig(fig, path)


def modified_equilibria(rows, c1: float, omega0: float, path) -> None:
    """theta0, c0~, curvature and the largest eigenvalue real part of the modified law's
    equilibria against delta_star; ``rows``: (delta_star, theta0, c0~, curvature, max real
    part, stable) of each equilibrium."""
    plt = _pyplot()
    data = np.array([r[:5] for r in rows])
    stable = np.array([r[5] for r in rows])
    fig, axes = plt.subplots(4, 1, sharex=True, figsize=(6, 9))
    labels = ["theta0 (rad)", "c0~ (rad)", "curvature (1/m)", "max Re(lambda) (1/s)"]
    for ax, k, label in zip(axes, range(1, 5), labels):
        ax.plot(data[stable, 0], data[stable, k], "b.", ms=3, label="stable")
        ax.plot(data[~stable, 0], data[~stable, k], "r.", ms=3, label="unstable")
        ax.set_ylabel(label)
    axes[3].axhline(0.0, color="gray", lw=0.5)
    axes[0].legend()
    axes[-1].set_xlabel("delta_star (rad)")
    axes[0].set_title(f"modified-law equilibria, c1 = {c1}, omega0 = {omega0} rad/s")
    _savefig(fig, path)


_REGION_COLOURS = {"I": "#9ecae1", "II": "#fdae6b", "III": "#a1d99b"}


def _region_panel(ax, bike, c1s, omegas, c1_star) -> None:
    """Stable regions shaded on a fine grid, unstable white, the boundaries drawn."""
    from fmu_plant.analysis import stability
    C1, W = np.meshgrid(c1s, omegas, indexing="ij")
    region = stability.region_map(bike, c1s, omegas).region
    for k, (name, colour) in enumerate(_REGION_COLOURS.items()):
        ax.contourf(C1, W, (region == name).astype(float), levels=[0.5, 1.5], colors=[colour])
    gains = np.linspace(c1s[0], c1s[-1], 2000)
    edge = stability.stiffness_speed(bike, gains)
    ax.plot(gains, np.where(gains < 0, edge, np.nan), "k-", lw=1.0,
            label="omega_c(c1): omega_c^2 = a - b/c1")
    for sign in (1.0, -1.0):
        ax.plot(gains, np.where(gains > 0, sign * edge, np.nan), "k:", lw=1.0)
    if c1s[0] < c1_star < c1s[-1]:
        ax.axvline(c1_star, color="k", ls="--", lw=0.8, label=f"c1* = {c1_star:.4g}")
    ax.axhline(0.0, color="0.4", lw=0.6)
    ax.set_xlim(c1s[0], c1s[-1])
    ax.set_ylim(omegas[0], omegas[-1])


def regions(bike, result, region_ii, path) -> None:
    """The stability regions of upright running over (c1, omega0): stable regions shaded and
    labelled I/II/III on a fine grid, unstable white, the critical speed omega_c(c1), the
    stiffness boundary for c1 > 0 (dotted) and c1* (dashed); an inset enlarges Region II."""
    plt = _pyplot()
    c1s = np.linspace(result.c1[0], result.c1[-1], 701)
    omegas = np.linspace(result.omega0[0], result.omega0[-1], 701)
    fig, ax = plt.subplots(figsize=(8, 5.5))
    _region_panel(ax, bike, c1s, omegas, result.c1_star)
    for name, colour in _REGION_COLOURS.items():
        ax.plot([], [], "s", color=colour, ms=10, label=f"Region {name}")
    for name, (x, y) in {"I": (0.5 * c1s[0], 0.7 * omegas[-1]),
                         "III": (0.5 * (result.c1_star + c1s[-1]), 0.7 * omegas[-1])}.items():
        ax.text(x, y, name, fontsize=16, ha="center", va="center")
    if region_ii:
        box = (region_ii.c1_min - 1.0, region_ii.c1_max + 1.0,
               region_ii.omega0_min - 0.4, 0.4)
        inset = ax.inset_axes([0.42, 0.5, 0.26, 0.3])
        _region_panel(inset, bike, np.linspace(box[0], box[1], 301),
                      np.linspace(box[2], box[3], 301), result.c1_star)
        inset.text(0.5 * (region_ii.c1_min + region_ii.c1_max),
                   0.5 * region_ii.omega0_min, "II", fontsize=12, ha="center", va="center")
        inset.set_title("Region II (backward)", fontsize=8)
        inset.tick_params(labelsize=7)
        ax.indicate_inset_zoom(inset, edgecolor="0.3")
    ax.set_xlabel("c1 (rad/rad)")
    ax.set_ylabel("omega0 (rad/s; < 0: backward)")
    ax.set_title("upright stable running of the 2-D system (c0 = 0); white: unstable")
    ax.legend(fontsize=7, loc="lower left")
    _savefig(fig, path)
