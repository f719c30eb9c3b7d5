"""Plots of planned paths (like the paper's Figs. 5, 6 and 8), for tools and reports only.

matplotlib is imported inside :func:`plot_plans` (Agg canvas, no display, no pyplot state), and no
planner imports this module, so matplotlib stays off the robot's runtime import path.
"""

from __future__ import annotations

import pathlib
from typing import Sequence

import numpy as np

from robotnav.maps.grid import OccupancyGrid

_COLOURS = ("tab:red", "tab:blue", "tab:green", "tab:purple")


def plot_plans(out_path: str | pathlib.Path, grid: OccupancyGrid, inflation_radius_m: float,
               results: Sequence, title: str = "") -> pathlib.Path:
    """Draw the map, its inflated zone and, per result, the raw path, final path and key points."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    ny, nx = grid.shape
    o, res = grid.origin, grid.resolution
    extent = (o.x, o.x + nx * res, o.y, o.y + ny * res)
    img = np.ones((ny, nx, 3))
    img[grid.inflated(inflation_radius_m)] = (0.75, 0.85, 1.0)
    img[grid.unknown & ~grid.occupied] = (0.8, 0.8, 0.8)
    img[grid.occupied] = (0.0, 0.0, 0.0)
    fig = Figure(figsize=(7, 7 * ny / max(nx, 1) + 0.5))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    ax.imshow(img, origin="lower", extent=extent, interpolation="nearest")
    for i, r in enumerate(results):
        col = _COLOURS[i % len(_COLOURS)]
        m = r.metrics
        label = (f"{r.planner}{' + Bézier' if r.smoothed else ''}: {m.length_m:.2f} m, "
                 f"{m.turning_points} turns, {m.path_nodes} nodes")
        raw = r.raw_points
        ax.plot(raw[:, 0], raw[:, 1], ".", color=col, ms=2.5, alpha=0.6)
        ax.plot(raw[:, 0], raw[:, 1], "--", color=col, lw=0.8, alpha=0.6)
        pts = r.path.points
        ax.plot(pts[:, 0], pts[:, 1], "-", color=col, lw=1.8, label=label)
        kp = r.path.key_points
        ax.plot(kp[:, 0], kp[:, 1], "o", mfc="none", mec=col, ms=6)
        ax.plot(*raw[0], "g^", ms=9)
        ax.plot(*raw[-1], "r*", ms=11)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal")
    if title:
        ax.set_title(title)
    if results:
        ax.legend(loc="upper left", fontsize=7, framealpha=0.9)
    out = pathlib.Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110, bbox_inches="tight")
    return out
