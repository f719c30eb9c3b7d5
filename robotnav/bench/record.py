"""``robotnav bench record``: what recording costs the control cycle.

The full stack on ``lab_dynamic`` (``config/sim.yaml``, 20 Hz), paced in real time as on the robot
(the loop sleeps between cycles; the telemetry writer works in that idle time), run alternately
without telemetry and with everything on (``--record`` to a temporary MCAP file and the black
box), the same simulated seconds each; then one run with telemetry on and off by turns of 1 s, so
both samples see the same load of a busy machine. Printed: the loop's cycle-time median and p99 of each
variant (pooled over its runs), their ratio (with / without) and the messages dropped. The issue's
target: p99 grows by at most 10 %.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
import tempfile
import time

import numpy as np

from robotnav.bench.loop import CONFIG, SCENARIO


def _run(sim_s: float, telemetry_dir: pathlib.Path | None) -> tuple[np.ndarray, dict]:
    from robotnav.config import load_config
    from robotnav.runtime.sim_harness import Mission
    from robotnav.runtime.wiring import build_sim_stack
    from robotnav.sim.scenario import load_scenario
    from robotnav.telemetry.options import TelemetryOptions
    from robotnav.telemetry.simrun import sim_telemetry

    cfg = load_config(CONFIG)
    scenario = load_scenario(SCENARIO, cfg.geometry.footprint_radius_m, unknown_is_occupied=cfg.map.unknown_is_occupied)
    scenario = dataclasses.replace(scenario, time_limit_s=sim_s)
    mission = Mission(cfg, scenario, realtime=True)
    tel = None
    factory = build_sim_stack
    if telemetry_dir is not None:
        opts = TelemetryOptions(record=telemetry_dir / f"bench-{time.monotonic_ns()}.mcap",
                                blackbox_dir=telemetry_dir / "blackbox")
        factory, tel = sim_telemetry(opts, mission, scenario, cfg.navigation.mode)
    try:
        mission.run(factory, mode=cfg.navigation.mode)
    finally:
        if tel is not None:
            tel.close()
    cycle_ms = mission.loop.cycle_s.values() * 1e3
    return cycle_ms[5:], (tel.stats() if tel is not None else {})  # the first cycles load numba


def _run_interleaved(sim_s: float, d: pathlib.Path, window_s: float = 1.0) -> tuple[np.ndarray, np.ndarray, dict]:
    """One run whose telemetry is on and off by turns of ``window_s`` simulated seconds: the two
    samples see the same machine load, interleaved finely. (cycle ms with, cycle ms without.)"""
    from robotnav.config import load_config
    from robotnav.runtime.sim_harness import Mission
    from robotnav.sim.scenario import load_scenario
    from robotnav.telemetry.options import TelemetryOptions
    from robotnav.telemetry.session import TappedStack
    from robotnav.telemetry.simrun import sim_telemetry

    cfg = load_config(CONFIG)
    scenario = load_scenario(SCENARIO, cfg.geometry.footprint_radius_m, unknown_is_occupied=cfg.map.unknown_is_occupied)
    scenario = dataclasses.replace(scenario, time_limit_s=sim_s)
    mission = Mission(cfg, scenario, realtime=True)
    opts = TelemetryOptions(record=d / f"bench-{time.monotonic_ns()}.mcap", blackbox_dir=d / "blackbox")
    factory, tel = sim_telemetry(opts, mission, scenario, cfg.navigation.mode)
    n = int(sim_s * cfg.loop.rate_hz) + 10
    on = np.zeros(n, dtype=bool)
    count = [0]

    class Toggled(TappedStack):
        def cycle(self, now, stages):
            k = count[0]
            count[0] += 1
            if int(now / window_s) % 2 == 0:
                if k < n:
                    on[k] = True
                return super().cycle(now, stages)
            self._tap.take()  # telemetry off: what the taps saw is dropped
            return self._stack.cycle(now, stages)

    def toggled_factory(ctx):
        t = factory(ctx)
        return Toggled(t._stack, t._tel, t._tap, t._loop_getter)

    try:
        mission.run(toggled_factory, mode=cfg.navigation.mode)
    finally:
        tel.close()
    c = mission.loop.cycle_s.values() * 1e3
    mask = on[:len(c)]
    keep = np.arange(len(c)) >= 5  # the first cycles load numba
    return c[mask & keep], c[~mask & keep], tel.stats()


def run(quick: bool = False) -> dict:
    from robotnav.planning import warm_up

    warm_up()
    load = os.getloadavg()[0]
    sim_s, pairs = (6.0, 1) if quick else (12.0, 2)
    off: list[np.ndarray] = []
    on: list[np.ndarray] = []
    dropped = messages = 0
    with tempfile.TemporaryDirectory(prefix="robotnav-bench-record-") as d:
        for _ in range(pairs):  # alternated: both variants see the same drift in the machine's load
            off.append(_run(sim_s, None)[0])
            c, st = _run(sim_s, pathlib.Path(d))
            on.append(c)
            dropped += int(st.get("dropped", 0))
            messages += int(st.get("messages", 0))
        ion, ioff, ist = _run_interleaved(sim_s * pairs, pathlib.Path(d))
    a, b = np.concatenate(off), np.concatenate(on)
    out: dict = {"scenario": SCENARIO.stem, "sim_s_per_run": sim_s, "runs_per_variant": pairs,
           "cycles_off": int(a.size), "cycles_on": int(b.size),
           "off_ms_p50": round(float(np.median(a)), 4), "off_ms_p99": round(float(np.percentile(a, 99)), 4),
           "on_ms_p50": round(float(np.median(b)), 4), "on_ms_p99": round(float(np.percentile(b, 99)), 4),
           "messages_written": messages, "snapshots_dropped": dropped,
           "load_average_1min_before": round(load, 2), "load_average_1min_after": round(os.getloadavg()[0], 2)}
    out["interleaved"] = {"window_s": 1.0, "cycles_on": int(ion.size), "cycles_off": int(ioff.size),
                          "on_ms_p50": round(float(np.median(ion)), 4), "on_ms_p99": round(float(np.percentile(ion, 99)), 4),
                          "off_ms_p50": round(float(np.median(ioff)), 4), "off_ms_p99": round(float(np.percentile(ioff, 99)), 4),
                          "dropped": int(ist.get("dropped", 0))}
    il = out["interleaved"]
    il["ratio_p50"] = round(il["on_ms_p50"] / max(il["off_ms_p50"], 1e-9), 3)
    il["ratio_p99"] = round(il["on_ms_p99"] / max(il["off_ms_p99"], 1e-9), 3)
    out["ratio_p50"] = round(out["on_ms_p50"] / max(out["off_ms_p50"], 1e-9), 3)
    out["ratio_p99"] = round(out["on_ms_p99"] / max(out["off_ms_p99"], 1e-9), 3)
    print(f"  cycle without telemetry: p50 {out['off_ms_p50']:.2f} ms, p99 {out['off_ms_p99']:.2f} ms "
          f"({out['cycles_off']} cycles)")
    print(f"  cycle with --record and the black box: p50 {out['on_ms_p50']:.2f} ms, p99 {out['on_ms_p99']:.2f} ms "
          f"({out['cycles_on']} cycles; {messages} messages, {dropped} snapshots dropped)")
    print(f"  ratio with / without: p50 {out['ratio_p50']:.3f}, p99 {out['ratio_p99']:.3f} (target p99 <= 1.10); "
          f"load average {load:.1f} -> {out['load_average_1min_after']:.1f}")
    print(f"  one run, telemetry on and off by turns of 1 s: on p50 {il['on_ms_p50']:.2f} / p99 {il['on_ms_p99']:.2f} ms, "
          f"off p50 {il['off_ms_p50']:.2f} / p99 {il['off_ms_p99']:.2f} ms: ratio p50 {il['ratio_p50']:.3f}, "
          f"p99 {il['ratio_p99']:.3f}")
    return out
