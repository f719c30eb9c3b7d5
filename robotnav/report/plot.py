"""The plot and the animation of a run (:class:`~robotnav.report.trace.RunTrace`).

matplotlib (the ``plot`` extra) is imported inside the functions, with the Agg backend: nothing
here is loaded on the robot's runtime path. Both functions return what they drew, read back from
the figure's artists (legend entries, plan lines, frames), so tests and callers can check the
content, not only that a file appeared.
"""

from __future__ import annotations

import dataclasses
import math
import os
from typing import Any

import numpy as np

from robotnav.report.trace import RunTrace

NICE_STEPS_S = (1.0, 2.0, 5.0, 10.0, 15.0, 20.0, 30.0, 60.0, 120.0, 300.0, 600.0)


@dataclasses.dataclass(frozen=True)
class Closest:
    """A person's closest approach to the robot: when, where each was, and how far apart."""

    person: int
    t_s: float
    robot_xy: tuple[float, float]
    person_xy: tuple[float, float]
    distance_m: float


@dataclasses.dataclass(frozen=True)
class PlotContents:
    """What :func:`plot_trace` drew, read back from the figure."""

    legend: list[str]                 # the legend's entries, in order
    plans: list[np.ndarray]           # the plan lines' xy, first plan first, then the replans
    driven_points: int                # vertices of the driven path drawn
    estimate_drawn: bool
    colour_by: str                    # "speed" or "time"
    closest: list[Closest]
    time_mark_step_s: float


def driven(trace: RunTrace) -> tuple[np.ndarray, str]:
    """The path the robot drove: the truth when known (simulation), else the estimate."""
    if len(trace.truth):
        return np.asarray(trace.truth, dtype=float).reshape(-1, 4), "truth"
    return np.asarray(trace.estimate, dtype=float).reshape(-1, 4), "estimate"


def closest_approaches(trace: RunTrace) -> list[Closest]:
    """For each person, the moment of the smallest distance to the robot (centre to centre),
    over the times both are known: the person's position is interpolated at the robot's times."""
    path, _ = driven(trace)
    out: list[Closest] = []
    for i, track in enumerate(trace.people):
        tr = np.asarray(track, dtype=float).reshape(-1, 3)
        if not len(tr) or not len(path):
            continue
        inside = (path[:, 0] >= tr[0, 0] - 1e-9) & (path[:, 0] <= tr[-1, 0] + 1e-9)
        if not inside.any():
            continue
        rows = path[inside]
        px = np.interp(rows[:, 0], tr[:, 0], tr[:, 1])
        py = np.interp(rows[:, 0], tr[:, 0], tr[:, 2])
        d = np.hypot(rows[:, 1] - px, rows[:, 2] - py)
        k = int(np.argmin(d))
        out.append(Closest(i, float(rows[k, 0]), (float(rows[k, 1]), float(rows[k, 2])),
                           (float(px[k]), float(py[k])), float(d[k])))
    return out


def time_mark_step(duration_s: float, marks: int = 8) -> float:
    """A round step giving about ``marks`` time marks over ``duration_s``."""
    for s in NICE_STEPS_S:
        if duration_s / s <= marks:
            return s
    return NICE_STEPS_S[-1]


def pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def draw_map(ax, trace: RunTrace) -> tuple[float, float, float, float] | None:
    g = trace.grid
    if g is None:
        return None
    o = g.origin
    extent = (o.x, o.x + g.width_m, o.y, o.y + g.height_m)
    unknown = g.unknown if g.unknown is not None else np.zeros_like(g.occupied)
    shade = np.where(g.occupied, 0.15, np.where(unknown, 0.7, 1.0))
    ax.imshow(shade, origin="lower", extent=extent, cmap="gray", vmin=0, vmax=1,
              interpolation="nearest", zorder=0)
    return extent


def set_limits(ax, trace: RunTrace, extent, margin_m: float = 1.0) -> None:
    """Zoom on what the run covered (the driven path, the plans, the people, start and goal, with
    a margin), inside the map when there is one; equal aspect, metres on the axes."""
    pts = [np.asarray(a, dtype=float).reshape(-1, 4)[:, 1:3] for a in (trace.truth, trace.estimate)]
    pts += [np.asarray(p, dtype=float).reshape(-1, 3)[:, 1:3] for p in trace.people]
    pts += [np.asarray(xy, dtype=float).reshape(-1, 2) for _, xy in trace.plans]
    pts += [np.array([trace.start[:2]])] if trace.start is not None else []
    pts += [np.array([trace.goal[:2]])] if trace.goal is not None else []
    allp = np.vstack(pts) if pts else np.zeros((0, 2))
    allp = allp[np.isfinite(allp).all(axis=1)]
    if len(allp):
        lo, hi = allp.min(axis=0) - margin_m, allp.max(axis=0) + margin_m
        if extent is not None:
            lo = np.maximum(lo, (extent[0], extent[2]))
            hi = np.minimum(hi, (extent[1], extent[3]))
        if (hi > lo).all():
            ax.set_xlim(lo[0], hi[0])
            ax.set_ylim(lo[1], hi[1])
    elif extent is not None:
        ax.set_xlim(extent[0], extent[1])
        ax.set_ylim(extent[2], extent[3])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def fit_figure(fig, ax, width_in: float, extra_h_in: float) -> None:
    """Size the figure to the axes' data aspect (the zoomed area), within sane bounds."""
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    aspect = abs(y1 - y0) / max(abs(x1 - x0), 1e-9)
    fig.set_size_inches(width_in, min(max(width_in * 0.8 * aspect, 0.45 * width_in), 1.5 * width_in)
                        + extra_h_in)


def _save(fig, out: str | os.PathLike[str], dpi: int, option: str) -> None:
    from robotnav.core.outputs import writing

    with writing(out, option):
        fig.savefig(out, dpi=dpi)


def plot_trace(trace: RunTrace, out_png: str | os.PathLike[str], *, colour_by: str = "speed",
               dpi: int = 110, option: str = "--plot") -> PlotContents:
    """Plot the run into ``out_png`` (the format from its suffix): the map, the first plan and
    each replan (faded), the driven path coloured by speed (or time) with a colourbar, the
    estimate drawn over it, the people along their tracks with time marks and where the robot
    was at each one's closest approach, start and goal; the title is the trace's. A failure to
    write is a one-line UsageError naming ``option``."""
    if colour_by not in ("speed", "time"):
        raise ValueError(f"colour_by: expected 'speed' or 'time', got {colour_by!r}")
    plt = pyplot()
    from matplotlib.collections import LineCollection

    path, path_kind = driven(trace)
    fig, ax = plt.subplots(figsize=(8.0, 8.0))
    try:
        extent = draw_map(ax, trace)

        # plans: the replans faded underneath, the first plan on top of them
        plans = [(t, np.asarray(xy, dtype=float).reshape(-1, 2)) for t, xy in trace.plans]
        plans = [(t, xy) for t, xy in plans if len(xy) >= 1]
        for k, (_, xy) in enumerate(plans[1:]):
            ax.plot(xy[:, 0], xy[:, 1], "-", color="tab:green", lw=0.9, alpha=0.3, zorder=2,
                    gid="plan", label=f"replans ({len(plans) - 1})" if k == 0 else None)
        if plans:
            xy = plans[0][1]
            ax.plot(xy[:, 0], xy[:, 1], "--", color="darkgreen", lw=1.8, zorder=3, gid="plan-first",
                    label="first plan")

        # the driven path, coloured
        step = time_mark_step(float(path[-1, 0] - path[0, 0])) if len(path) > 1 else 0.0
        used_colour = ""
        if len(path) >= 2:
            if colour_by == "speed" and len(trace.estimate) >= 2 and \
                    len(trace.speed_mps) == len(trace.estimate):
                value = np.interp(path[:, 0], np.asarray(trace.estimate)[:, 0], trace.speed_mps)
                used_colour, cmap, cbar_label = "speed", "viridis", "speed (m/s)"
            else:
                value = path[:, 0] - path[0, 0]
                used_colour, cmap, cbar_label = "time", "plasma", "time (s)"
            segs = np.stack([path[:-1, 1:3], path[1:, 1:3]], axis=1)
            lc = LineCollection(list(segs), cmap=cmap, linewidths=3.0, zorder=4, gid="driven")
            lc.set_array(0.5 * (value[:-1] + value[1:]))
            ax.add_collection(lc)
            # the legend's sample in the colour map's middle (a collection's own would not be)
            ax.plot([], [], "-", lw=3.0, color=plt.get_cmap(cmap)(0.6), label=f"driven ({path_kind})")
            fig.colorbar(lc, ax=ax, label=cbar_label, shrink=0.8, pad=0.02)
            _time_marks(ax, path, step, color="k", label=None)

        estimate_drawn = False
        est = np.asarray(trace.estimate, dtype=float).reshape(-1, 4)
        if path_kind == "truth" and len(est) >= 2:
            ax.plot(est[:, 1], est[:, 2], "--", color="crimson", lw=0.9, zorder=6,
                    dashes=(4, 2), gid="estimate", label="estimate")
            estimate_drawn = True

        closest = closest_approaches(trace)
        for i, track in enumerate(trace.people):
            tr = np.asarray(track, dtype=float).reshape(-1, 3)
            if not len(tr):
                continue
            ax.plot(tr[:, 1], tr[:, 2], ":", color="tab:orange", lw=1.4, zorder=5, gid="person",
                    label="people" if i == 0 else None)
            ax.plot(tr[-1:, 1], tr[-1:, 2], "o", mfc="none", mec="tab:orange", ms=6, zorder=5)
            if step > 0:
                _time_marks(ax, tr, step, color="tab:orange", label=None)
        for k, c in enumerate(closest):
            ax.plot([c.robot_xy[0], c.person_xy[0]], [c.robot_xy[1], c.person_xy[1]], "-",
                    color="magenta", lw=1.0, zorder=7)
            ax.plot([c.person_xy[0]], [c.person_xy[1]], "o", color="tab:orange", mec="magenta",
                    ms=8, zorder=8, gid="closest-person",
                    label="person at closest approach" if k == 0 else None)
            ax.plot([c.robot_xy[0]], [c.robot_xy[1]], "s", color="white", mec="magenta", ms=7,
                    zorder=8, gid="closest-robot", label="robot at that moment" if k == 0 else None)
            ax.annotate(f"{c.distance_m:.2f} m @ {c.t_s:.1f} s", c.person_xy, textcoords="offset points",
                        xytext=(6, 6), fontsize=7, color="magenta", zorder=9)
        if step > 0 and len(path) >= 2:
            ax.plot([], [], "o", ms=3, color="0.3", label=f"time marks every {step:g} s")

        if trace.start is not None:
            sx, sy, syaw = trace.start
            ax.plot([sx], [sy], "o", color="k", ms=7, zorder=9, label="start")
            ax.annotate("", (sx + 0.4 * math.cos(syaw), sy + 0.4 * math.sin(syaw)), (sx, sy),
                        arrowprops={"arrowstyle": "->", "color": "k"}, zorder=9)
        if trace.goal is not None:
            ax.plot([trace.goal[0]], [trace.goal[1]], "*", color="gold", mec="k", ms=15, zorder=9,
                    label="goal")
        set_limits(ax, trace, extent)
        fit_figure(fig, ax, 8.0, 1.0)
        ax.set_title(trace.title, fontsize=9)
        leg = ax.legend(loc="best", fontsize=7, framealpha=0.85)
        fig.tight_layout()
        _save(fig, out_png, dpi, option)
        lines = [ln for ln in ax.lines if ln.get_gid() in ("plan", "plan-first")]
        drawn = [np.asarray(ln.get_xydata()) for ln in lines if ln.get_gid() == "plan-first"]
        drawn += [np.asarray(ln.get_xydata()) for ln in lines if ln.get_gid() == "plan"]
        driven_n = sum(len(c.get_segments()) + 1 for c in ax.collections if c.get_gid() == "driven")
        return PlotContents(legend=[t.get_text() for t in leg.get_texts()] if leg else [],
                            plans=drawn, driven_points=driven_n, estimate_drawn=estimate_drawn,
                            colour_by=used_colour, closest=closest, time_mark_step_s=step)
    finally:
        plt.close(fig)


def _time_marks(ax, rows: np.ndarray, step_s: float, color: str, label: str | None) -> None:
    """Dots labelled with the time at every ``step_s`` (on the track's own clock)."""
    if step_s <= 0 or len(rows) < 1:
        return
    t0 = math.ceil(rows[0, 0] / step_s) * step_s
    marks = np.arange(t0, rows[-1, 0] + 1e-9, step_s)
    if not len(marks):
        return
    x = np.interp(marks, rows[:, 0], rows[:, 1])
    y = np.interp(marks, rows[:, 0], rows[:, 2])
    ax.plot(x, y, "o", ms=3, color=color, zorder=6, label=label)
    for tm, xm, ym in zip(marks, x, y, strict=True):
        ax.annotate(f"{tm:g}", (xm, ym), textcoords="offset points", xytext=(3, -8), fontsize=6,
                    color=color, zorder=6)
