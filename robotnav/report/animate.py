"""The animation of a run (:class:`~robotnav.report.trace.RunTrace`) as a GIF: the robot's
footprint and heading, its scan, the current plan, the DWA's best candidate trajectories and the
chosen one, the people, the path driven so far.

Frames are the trace's animation frames (``scans``/``dwa``), or evenly spaced times of the driven
path when it has none, decimated to ``max_frames``. The still part (map, axes, legend, start and
goal) is rendered once; each frame restores it and draws only the moving artists (matplotlib's
blitting), which is several times faster than redrawing the figure the way
``matplotlib.animation``'s writers do (each of their frames is a full ``savefig``). Each frame is
kept as a palette image (a third of RGB's memory) and Pillow writes the GIF.
"""

from __future__ import annotations

import dataclasses
import math
import os
from typing import Sequence

import numpy as np

from robotnav.report.plot import draw_map, driven, fit_figure, pyplot, set_limits
from robotnav.report.trace import RunTrace

TRAIL_S = 4.0  # how much of each person's past track is drawn behind them


@dataclasses.dataclass(frozen=True)
class AnimationContents:
    frames: int                      # frames written
    times_s: np.ndarray              # the run's time at each frame
    legend: list[str]
    fps: float


def frame_times(trace: RunTrace, max_frames: int) -> np.ndarray:
    """The times of the frames: the trace's animation frames when it has some, else the driven
    path's cycles; at most ``max_frames``, evenly spread over the run, first and last kept."""
    if max_frames < 1:
        raise ValueError(f"max_frames must be >= 1, got {max_frames}")
    if trace.scans:
        t = np.array([s[0] for s in trace.scans], dtype=float)
    elif trace.dwa:
        t = np.array([d[0] for d in trace.dwa], dtype=float)
    else:
        t = driven(trace)[0][:, 0]
    if len(t) <= max_frames:
        return t
    return t[np.unique(np.round(np.linspace(0, len(t) - 1, max_frames)).astype(int))]


def _at(times: np.ndarray, t: float) -> int:
    """Index of the last entry at or before ``t`` (-1: none)."""
    return int(np.searchsorted(times, t + 1e-9, side="right")) - 1


def animate_trace(trace: RunTrace, out_gif: str | os.PathLike[str], *, max_frames: int = 300,
                  fps: float = 10.0, footprint_radius_m: float = 0.25,
                  person_radius_m: float | Sequence[float] = 0.25, dpi: int = 72,
                  option: str = "--animate") -> AnimationContents:
    """Write the animation of ``trace`` to ``out_gif``; a failure to write is a one-line
    UsageError naming ``option``. ``person_radius_m``: one for all, or one per ``trace.people``
    (the trace holds the people's centres only)."""
    plt = pyplot()
    from matplotlib.collections import EllipseCollection, LineCollection
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle
    from PIL import Image

    from robotnav.core.errors import UsageError
    from robotnav.core.outputs import writing

    times = frame_times(trace, max_frames)
    if not len(times):
        raise UsageError(f"{option}: nothing to animate: the run has no poses and no frames")
    path, path_kind = driven(trace)
    est = np.asarray(trace.estimate, dtype=float).reshape(-1, 4)
    show_est = path_kind == "truth" and len(est) > 0
    scan_t = np.array([s[0] for s in trace.scans], dtype=float)
    dwa_t = np.array([d[0] for d in trace.dwa], dtype=float)
    plans = [(float(t), np.asarray(xy, dtype=float).reshape(-1, 2)) for t, xy in trace.plans]
    plan_t = np.array([p[0] for p in plans], dtype=float)
    people = [np.asarray(p, dtype=float).reshape(-1, 3) for p in trace.people]

    fig, ax = plt.subplots(figsize=(6.4, 6.4), dpi=dpi)
    try:
        extent = draw_map(ax, trace)
        set_limits(ax, trace, extent)
        fit_figure(fig, ax, 6.4, 0.8)
        handles = []
        if trace.start is not None:
            ax.plot([trace.start[0]], [trace.start[1]], "o", color="k", ms=6, zorder=9)
        if trace.goal is not None:
            ax.plot([trace.goal[0]], [trace.goal[1]], "*", color="gold", mec="k", ms=13, zorder=9)
            handles.append(Line2D([], [], ls="", marker="*", color="gold", mec="k", ms=10, label="goal"))
        trail, = ax.plot([], [], "-", color="tab:blue", lw=1.2, alpha=0.7, zorder=3)
        plan_line, = ax.plot([], [], "--", color="darkgreen", lw=1.4, zorder=2)
        if plans:
            handles.append(Line2D([], [], ls="--", color="darkgreen", label="current plan"))
        scan = ax.scatter(np.zeros(0), np.zeros(0), s=3, color="red", zorder=4)
        if trace.scans:
            handles.append(Line2D([], [], ls="", marker=".", color="red", label="scan"))
        cands = LineCollection([], colors="0.45", linewidths=0.7, alpha=0.8, zorder=5)
        ax.add_collection(cands)
        chosen, = ax.plot([], [], "-", color="deepskyblue", lw=2.2, zorder=6)
        if any(len(c) for _, c in trace.dwa):
            handles.append(Line2D([], [], color="0.45", lw=0.7, label="DWA candidates"))
            handles.append(Line2D([], [], color="deepskyblue", lw=2.2, label="DWA chosen"))
        body = Circle((0.0, 0.0), footprint_radius_m, facecolor="tab:blue", edgecolor="k",
                      alpha=0.6, zorder=7)
        ax.add_patch(body)
        heading, = ax.plot([], [], "-", color="k", lw=1.5, zorder=8)
        handles.append(Line2D([], [], ls="", marker="o", mfc="tab:blue", mec="k", ms=9,
                              label=f"robot ({path_kind})"))
        est_mark, = ax.plot([], [], "x", color="crimson", ms=7, mew=1.5, zorder=9)
        if show_est:
            handles.append(Line2D([], [], ls="", marker="x", color="crimson", label="estimate"))
        radii = np.broadcast_to(np.asarray(person_radius_m, dtype=float), (len(people),))
        folk = EllipseCollection(2 * radii, 2 * radii, np.zeros(len(people)), units="xy",
                                 offsets=np.full((len(people), 2), np.nan), offset_transform=ax.transData,
                                 facecolors="tab:orange", edgecolors="k", alpha=0.8, zorder=7)
        ax.add_collection(folk)
        folk_trails = LineCollection([], colors="tab:orange", linewidths=1.0, linestyles=":", zorder=6)
        ax.add_collection(folk_trails)
        if any(len(p) for p in people):
            handles.append(Line2D([], [], ls="", marker="o", color="tab:orange", mec="k", label="people"))
        leg = ax.legend(handles=handles, loc="upper left", fontsize=7, framealpha=0.85)
        head = trace.title.split("\n")[0]
        title = ax.set_title(f"{head}\nt = {0.0:6.1f} s", fontsize=8)
        fig.tight_layout()

        def update(t: float) -> None:
            i = max(_at(path[:, 0], t), 0) if len(path) else -1
            if i >= 0:
                x, y, yaw = path[i, 1], path[i, 2], path[i, 3]
                trail.set_data(path[: i + 1, 1], path[: i + 1, 2])
                body.set_center((x, y))
                heading.set_data([x, x + 1.6 * footprint_radius_m * math.cos(yaw)],
                                 [y, y + 1.6 * footprint_radius_m * math.sin(yaw)])
            if show_est:
                k = max(_at(est[:, 0], t), 0)
                est_mark.set_data([est[k, 1]], [est[k, 2]])
            k = _at(plan_t, t)
            if k >= 0:
                plan_line.set_data(plans[k][1][:, 0], plans[k][1][:, 1])
            k = _at(scan_t, t)
            scan.set_offsets(trace.scans[k][1] if k >= 0 else np.zeros((0, 2)))
            k = _at(dwa_t, t)
            trajs = trace.dwa[k][1] if k >= 0 else []
            chosen.set_data(trajs[0][:, 0] if trajs else [], trajs[0][:, 1] if trajs else [])
            cands.set_segments([np.asarray(c)[:, :2] for c in trajs[1:]])
            now, tails = np.full((len(people), 2), np.nan), []
            for n, p in enumerate(people):
                if len(p) and p[0, 0] - 1e-9 <= t <= p[-1, 0] + 1e-9:
                    now[n] = (np.interp(t, p[:, 0], p[:, 1]), np.interp(t, p[:, 0], p[:, 2]))
                    past = p[(p[:, 0] >= t - TRAIL_S) & (p[:, 0] <= t), 1:3]
                    if len(past) >= 2:
                        tails.append(past)
            folk.set_offsets(now)
            folk_trails.set_segments(tails)
            title.set_text(f"{head}\nt = {t:6.1f} s")

        moving = [trail, plan_line, scan, cands, chosen, body, heading, est_mark, folk_trails, folk, title]
        for a in moving:
            a.set_animated(True)
        canvas = fig.canvas
        canvas.draw()  # the still part, without the animated artists
        background = canvas.copy_from_bbox(fig.bbox)
        images = []
        for t in times:
            update(float(t))
            canvas.restore_region(background)
            for a in moving:
                fig.draw_artist(a)
            rgba = np.asarray(canvas.buffer_rgba())
            images.append(Image.fromarray(rgba[:, :, :3]).quantize(colors=64, method=Image.Quantize.FASTOCTREE))
        with writing(out_gif, option):
            images[0].save(out_gif, format="GIF", save_all=True, append_images=images[1:],
                           duration=max(int(round(1000.0 / fps)), 20), loop=0)
        return AnimationContents(frames=len(times), times_s=times,
                                 legend=[tx.get_text() for tx in leg.get_texts()], fps=fps)
    finally:
        plt.close(fig)
