"""Figures laid out like the paper's Figures 4 and 5, from a `Rollout`."""
from __future__ import annotations

import os

import numpy as np

__all__ = ["plot_rollout"]


def _mpl():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_rollout(rollout, path: str, title: str = "") -> str:
    """Eight panels as in the paper's Figures 4/5: (a) roll cyclic and (b) collective sticks,
    (c) roll and (d) height emulation errors, (e) F1 and (f) F2 thrusts, (g) height and (h)
    roll of the desired trajectory, the spacecraft and the helicopter. Writes a PNG to `path`."""
    plt = _mpl()
    r = {k: np.asarray(v) for k, v in rollout._asdict().items()
         if k not in ("spacecraft", "helicopter")}
    if r["t"].ndim != 1:
        raise ValueError("plot_rollout takes one (unbatched) rollout")
    m = r["valid"]
    t, tu = r["t"][m], r["t"][:-1][m[:-1]]
    fig, ax = plt.subplots(4, 2, figsize=(11, 11.5), sharex=True)
    ax = ax.ravel()

    def panel(i, letter, ylabel, curves, tt):
        for y, label, style in curves:
            ax[i].plot(tt, y, style, label=label, lw=1.4)
        ax[i].set_ylabel(ylabel)
        ax[i].ticklabel_format(axis="y", useOffset=False)
        lo = min(float(np.min(y)) for y, _, _ in curves)
        hi = max(float(np.max(y)) for y, _, _ in curves)
        mid, half = (lo + hi) / 2, (hi - lo) / 2
        if half < 1e-4 * abs(mid) + 1e-12:      # a constant signal: show it, not its rounding
            pad = max(0.5 * abs(mid), 1e-6)
            ax[i].set_ylim(mid - pad, mid + pad)
        ax[i].set_title(f"({letter})", loc="left", fontsize=10)
        ax[i].grid(alpha=0.3)
        ax[i].legend(fontsize=8, loc="best")

    u = m[:-1]
    panel(0, "a", "roll cyclic $\\delta_{roll}$ [rad]",
          [(r["delta_roll"][u], "applied", "C0-"),
           (r["delta_roll_newref"][u], "reference (Eq. 16)", "k--")], tu)
    panel(1, "b", "collective $\\delta_{coll}$ [rad]",
          [(r["delta_coll"][u], "applied", "C0-"),
           (r["delta_coll_newref"][u], "reference (Eq. 15)", "k--")], tu)
    panel(2, "c", "roll error [rad]",
          [(r["phi_h"][m] - r["phi_s"][m], "$\\phi_h - \\phi_s$ (emulation)", "C3-"),
           (r["phi_s"][m] - r["phi_d"][m], "$\\phi_s - \\phi_d$ (guidance)", "C7:")], t)
    panel(3, "d", "height error [m]",
          [(r["z_h"][m] - r["z_s"][m], "$z_h - z_s$ (emulation)", "C3-"),
           (r["z_s"][m] - r["z_d"][m], "$z_s - z_d$ (guidance)", "C7:")], t)
    panel(4, "e", "thrust $F_1$ [N]", [(r["f1"][u], "$F_1$", "C2-")], tu)
    panel(5, "f", "thrust $F_2$ [N]", [(r["f2"][u], "$F_2$", "C4-")], tu)
    panel(6, "g", "height above ground $-z$ [m]",
          [(-r["z_d"][m], "desired (Eq. 1)", "k--"), (-r["z_s"][m], "spacecraft", "C1-"),
           (-r["z_h"][m], "helicopter", "C0:")], t)
    panel(7, "h", "roll $\\phi$ [rad]",
          [(r["phi_d"][m], "desired (Eq. 2)", "k--"), (r["phi_s"][m], "spacecraft", "C1-"),
           (r["phi_h"][m], "helicopter", "C0:")], t)
    for a in ax[-2:]:
        a.set_xlabel("time [s]")
    return _save(plt, fig, path, title)


def _save(plt, fig, path: str, title: str) -> str:
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_monte_carlo(metrics: dict, inputs: dict, path: str, title: str = "") -> str:
    """Histogram and CDF of max|e_z|, and max|e_z| against z0 and phi0, over the runs that did
    not diverge. Writes a PNG to `path`."""
    plt = _mpl()
    ok = ~np.asarray(metrics["diverged"])
    e = np.asarray(metrics["max_ez"], float)[ok]
    fig, ax = plt.subplots(2, 2, figsize=(11, 8))
    ax = ax.ravel()
    ax[0].hist(e, bins=60, color="C0")
    ax[0].set_xlabel("max $|z_h - z_s|$ per landing [m]")
    ax[0].set_ylabel("landings")
    ax[0].set_title("(a) histogram", loc="left", fontsize=10)
    xs = np.sort(e)
    ax[1].plot(xs, np.arange(1, len(xs) + 1) / len(xs), color="C0")
    for q, ls in ((50, ":"), (90, "--"), (99, "-.")):
        v = np.percentile(e, q)
        ax[1].axvline(v, color="k", ls=ls, lw=1, label=f"p{q} = {v:.3g} m")
    ax[1].set_xlabel("max $|z_h - z_s|$ [m]")
    ax[1].set_ylabel("fraction of landings")
    ax[1].set_title("(b) cumulative distribution", loc="left", fontsize=10)
    ax[1].legend(fontsize=8)
    for i, (k, label) in enumerate((("z0", "initial z $z_0$ [m]"), ("phi0", "initial roll $\\phi_0$ [rad]"))):
        a = ax[2 + i]
        sc = a.scatter(np.asarray(inputs[k])[ok], e, s=3, alpha=0.5,
                       c=np.asarray(inputs["tf"])[ok], cmap="viridis")
        a.set_xlabel(label)
        a.set_ylabel("max $|z_h - z_s|$ [m]")
        a.set_title(f"({'cd'[i]}) error against {k} (colour: tf [s])", loc="left", fontsize=10)
        fig.colorbar(sc, ax=a, label="tf [s]")
    for a in ax:
        a.grid(alpha=0.3)
    return _save(plt, fig, path, title)
