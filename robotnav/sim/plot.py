"""Plot of a simulated mission (like the paper's Figs. 15 and 18): map, obstacles' tracks, the
planned path and the driven trajectory. matplotlib is imported here only (tools and reports)."""

from __future__ import annotations

import pathlib

import numpy as np


def plot_mission(mission, out: str | pathlib.Path, title: str = "") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Rectangle

    world = mission.world
    grid = world.static_map
    o = grid.origin
    extent = (o.x, o.x + grid.width_m, o.y, o.y + grid.height_m)
    fig, ax = plt.subplots(figsize=(7, 7 * grid.height_m / max(grid.width_m, 1e-9) * 0.9 + 0.5))
    ax.imshow(np.where(grid.blocked, 0.15, 1.0), origin="lower", extent=extent, cmap="gray",
              vmin=0, vmax=1, interpolation="nearest")
    for a in world.additions:  # in the world, not in the map
        cx, cy = a.position(0.0)
        if a.shape == "box":
            ax.add_patch(Rectangle((cx - a.half_x_m, cy - a.half_y_m), 2 * a.half_x_m, 2 * a.half_y_m,
                                   facecolor="tab:orange", edgecolor="k", hatch="//", alpha=0.8))
        else:
            ax.add_patch(Circle((cx, cy), a.radius_m, facecolor="tab:orange", edgecolor="k", hatch="//"))
    tr = mission.recorder.trace()
    for i, ob in enumerate(world.obstacles.obstacles):
        if tr["obstacles"].shape[1] > i:
            xy = tr["obstacles"][:, i, :2]
            ax.plot(xy[:, 0], xy[:, 1], ":", color="tab:blue", lw=1,
                    label="obstacle tracks" if i == 0 else None)
            cx, cy = xy[-1]
        else:
            cx, cy = ob.position(world.t)
        if ob.shape == "box":
            ax.add_patch(Rectangle((cx - ob.half_x_m, cy - ob.half_y_m), 2 * ob.half_x_m,
                                   2 * ob.half_y_m, facecolor="tab:blue", alpha=0.5))
        else:
            ax.add_patch(Circle((cx, cy), ob.radius_m, facecolor="tab:blue", alpha=0.5))
    path = getattr(mission.stack, "planned_path", None)
    if path is not None and len(path):
        pts = np.asarray(path.points)
        ax.plot(pts[:, 0], pts[:, 1], "--", color="tab:green", lw=1.5, label="global path")
    xy = tr["true_pose"][:, :2]
    ax.plot(xy[:, 0], xy[:, 1], "-", color="tab:red", lw=2, label="driven (truth)")
    est = tr["est_pose"]
    if np.isfinite(est).any():
        ax.plot(est[:, 0], est[:, 1], "-", color="tab:purple", lw=0.8, alpha=0.7, label="estimate")
    s, g = mission.scenario.start, mission.scenario.goal_xy
    ax.plot([s.x], [s.y], "o", color="k", ms=7, label="start")
    ax.plot([g[0]], [g[1]], "*", color="gold", mec="k", ms=14, label="goal")
    for c in world.collisions:
        ax.plot([c.x_m], [c.y_m], "x", color="magenta", ms=10, mew=2)
    ax.add_patch(Circle((world.pose.x, world.pose.y), world.robot.footprint_radius_m, fill=False,
                        edgecolor="tab:red"))
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or mission.scenario.name)
    ax.legend(loc="upper left", fontsize=7, framealpha=0.8)
    fig.tight_layout()
    out = pathlib.Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
