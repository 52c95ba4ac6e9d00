"""Figures of a three-dimensional rollout (docs/3d.md): both crafts' flight paths in 3-D and the
emulation errors channel by channel, from a `Rollout3D`."""
from __future__ import annotations

import numpy as np

from .plots import pyplot, save_figure, show_constant

__all__ = ["plot_rollout_3d"]

_ERRORS = (("x", "north $x_h - x_s$ [m]"), ("y", "east $y_h - y_s$ [m]"),
           ("z", "down $z_h - z_s$ [m]"), ("phi", "roll $\\phi_h - \\phi_s$ [rad]"),
           ("theta", "pitch $\\theta_h - \\theta_s$ [rad]"), ("psi", "yaw $\\psi_h - \\psi_s$ [rad]"))
_STICKS = (("coll", "collective"), ("roll", "roll cyclic"), ("pitch", "pitch cyclic"),
           ("yaw", "pedals (yaw)"))


def plot_rollout_3d(rollout, path: str, title: str = "") -> str:
    """Left: the spacecraft's and the helicopter's flight paths (north, east, height above
    ground), start and end marked. Right: the six emulation errors against time and the four
    applied sticks with their reference. Writes a PNG to `path`."""
    plt = pyplot()
    r = {k: np.asarray(v) for k, v in rollout._asdict().items()
         if k not in ("spacecraft", "helicopter")}
    if r["t"].ndim != 1:
        raise ValueError("plot_rollout_3d takes one (unbatched) rollout")
    m = r["valid"]
    u = m[:-1]
    t, tu = r["t"][m], r["t"][:-1][u]
    fig = plt.figure(figsize=(15, 10))
    grid = fig.add_gridspec(5, 3, width_ratios=(1.5, 1, 1))
    ax3 = fig.add_subplot(grid[:, 0], projection="3d")
    for craft, style, label in (("s", "C1-", "spacecraft"), ("h", "C0--", "helicopter")):
        x, y, h = r[f"x_{craft}"][m], r[f"y_{craft}"][m], -r[f"z_{craft}"][m]
        ax3.plot(x, y, h, style, lw=1.6, label=label)
        ax3.scatter([x[-1]], [y[-1]], [h[-1]], color=style[:2], marker="v", s=30)
    ax3.scatter([r["x_s"][0]], [r["y_s"][0]], [-r["z_s"][0]], color="k", marker="o", s=30,
                label="start")
    ax3.set_xlabel("north x [m]")
    ax3.set_ylabel("east y [m]")
    ax3.set_zlabel("height -z [m]")
    ax3.set_box_aspect(None, zoom=0.85)     # the z label inside its column (was over the next)
    ax3.legend(fontsize=8, loc="upper left")
    ax3.set_title("flight paths", fontsize=10)
    for i, (c, label) in enumerate(_ERRORS):
        ax = fig.add_subplot(grid[i % 3, 1 + i // 3])
        e = r[f"{c}_h"][m] - r[f"{c}_s"][m]
        ax.plot(t, e, "C3-", lw=1.3)
        ax.set_ylabel(label, fontsize=8)
        show_constant(ax, [e])
        ax.set_title(f"max |.| = {np.max(np.abs(e)):.3g}", fontsize=8, loc="right")
        ax.grid(alpha=0.3)
    for i, (c, label) in enumerate(_STICKS):
        ax = fig.add_subplot(grid[3 + i // 2, 1 + i % 2])
        ax.plot(tu, r[f"delta_{c}"][u], "C0-", lw=1.2, label="applied")
        ax.plot(tu, r[f"delta_{c}_newref"][u], "k--", lw=1.0, label="reference")
        ax.set_ylabel(f"{label} [rad]", fontsize=8)
        show_constant(ax, [r[f"delta_{c}"][u], r[f"delta_{c}_newref"][u]])
        ax.grid(alpha=0.3)
        if i == 0:
            ax.legend(fontsize=7)
        if i >= 2:
            ax.set_xlabel("time [s]")
    return save_figure(plt, fig, path, title)
