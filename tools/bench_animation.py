"""How long ``robotnav sim --animate`` takes to render, per frame, against a full redraw per frame.

Runs a scenario once with animation frames, then renders its GIF ``--repeat`` times with
:func:`robotnav.report.animate.animate_trace` (blitting: the still part drawn once) and as many
times with a baseline that redraws the whole figure per frame through matplotlib's PillowWriter
(what ``FuncAnimation.save(writer="pillow")`` does), on the same figure content. Prints medians
of wall and CPU milliseconds per frame and their ratio; both measured in this run, so the ratio
holds on a loaded machine where the absolute figures do not.

    .venv/bin/python tools/bench_animation.py lab_dynamic --frames 60 --repeat 3
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time

from robotnav.config import load_config
from robotnav.core import resources
from robotnav.report.animate import animate_trace, frame_times
from robotnav.report.plot import draw_map, fit_figure, pyplot, set_limits
from robotnav.report.trace import RunTrace, trace_from_mission
from robotnav.runtime.sim_harness import Mission
from robotnav.runtime.wiring import build_sim_stack
from robotnav.sim.scenario import load_scenario


def full_redraw(trace: RunTrace, out: str, max_frames: int) -> int:
    """The baseline: the same map, legend and moving scan, every frame a full savefig."""
    plt = pyplot()
    from matplotlib.animation import PillowWriter

    times = frame_times(trace, max_frames)
    fig, ax = plt.subplots(figsize=(6.4, 6.4), dpi=72)
    extent = draw_map(ax, trace)
    set_limits(ax, trace, extent)
    fit_figure(fig, ax, 6.4, 0.8)
    scan = ax.scatter([], [], s=3, color="red", label="scan")
    ax.legend(loc="upper left", fontsize=7)
    title = ax.set_title("", fontsize=8)
    fig.tight_layout()
    writer = PillowWriter(fps=10)
    scan_t = [s[0] for s in trace.scans]
    with writer.saving(fig, out, 72):
        for t in times:
            k = max(0, sum(1 for s in scan_t if s <= t) - 1)
            scan.set_offsets(trace.scans[k][1])
            title.set_text(f"t = {t:6.1f} s")
            writer.grab_frame()
    plt.close(fig)
    return len(times)


def timed(fn) -> tuple[float, float, int]:
    w0, c0 = time.perf_counter(), time.process_time()
    n = fn()
    return time.perf_counter() - w0, time.process_time() - c0, n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default="lab_dynamic")
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    cfg = load_config(resources.resolve("config", "sim", "--config"))
    sc = load_scenario(resources.resolve("scenario", args.scenario, "scenario"), cfg.geometry.footprint_radius_m)
    m = Mission(cfg, sc, frames=300)
    result = m.run(build_sim_stack)
    trace = trace_from_mission(m, result)
    print(f"{args.scenario}: {result['time_s']:.1f} s simulated, {len(trace.scans)} frames kept")
    ours, base = [], []
    with tempfile.TemporaryDirectory() as d:
        full_redraw(trace, f"{d}/warm.gif", 2)  # imports and font cache, not measured
        for _ in range(args.repeat):
            w, c, n = timed(lambda: animate_trace(trace, f"{d}/a.gif", max_frames=args.frames).frames)
            ours.append((w / n, c / n))
            w, c, n = timed(lambda: full_redraw(trace, f"{d}/b.gif", args.frames))
            base.append((w / n, c / n))
    for name, rows in (("blitted (animate_trace)", ours), ("full redraw (PillowWriter)", base)):
        print(f"{name:28s} wall {statistics.median(r[0] for r in rows) * 1e3:7.1f} ms/frame   "
              f"cpu {statistics.median(r[1] for r in rows) * 1e3:7.1f} ms/frame")
    ratio = statistics.median(b[1] for b in base) / statistics.median(o[1] for o in ours)
    print(f"full redraw / blitted (cpu): {ratio:.2f}x")


if __name__ == "__main__":
    main()
