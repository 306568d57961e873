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
    om2 = result["a"] - result["b"] / gains
    fig, ax = plt.subplots()
    ax.plot(gains, np.sqrt(np.where(om2 > 0, om2, np.nan)))
    ax.plot([c1], [result["omega_c"]], "o")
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


def regions(result, c1_lo: float, c1_hi: float, path) -> None:
    """The region map ``result`` (stability.region_map) over (c1, omega0), a colour per region
    and stability, the singular gain c1* dashed when inside (c1_lo, c1_hi)."""
    plt = _pyplot()
    code = {"none": 0, "I": 1, "II": 2, "III": 3}
    z = np.vectorize(code.get)(result["region"]) + 4 * result["stable"]
    fig, ax = plt.subplots()
    ax.pcolormesh(result["c1"], result["omega0"], z.T, shading="nearest", cmap="tab10",
                  vmin=0, vmax=9)
    for name, k in code.items():
        for s in (False, True):
            if np.any((result["region"] == name) & (result["stable"] == s)):
                ax.plot([], [], "s", color=plt.get_cmap("tab10")((k + 4 * s) / 9.0),
                        label=f"{name} {'stable' if s else 'unstable'}")
    if c1_lo < result["c1_star"] < c1_hi:
        ax.axvline(result["c1_star"], color="k", ls="--", lw=0.8)
    ax.set_xlabel("c1 (rad/rad)")
    ax.set_ylabel("omega0 (rad/s)")
    ax.set_title("upright stability of the 2-D system (c0 = 0)")
    ax.legend(fontsize=7)
    _savefig(fig, path)
