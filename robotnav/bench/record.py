"""``robotnav bench record``: what recording costs the control cycle.

The full stack on ``lab_dynamic`` (``config/sim.yaml``, 20 Hz), paced in real time as on the robot
(the loop sleeps between cycles; the telemetry writer process works meanwhile), repeated: each
repeat is a run without telemetry, a run with everything on (``--record`` to a temporary MCAP
file and the black box), the same simulated seconds each, and two runs with telemetry on and off
by turns of 1 s, in opposite phases (both samples see the same load of a busy machine, and each
stretch of the route is measured with and without). Printed: per repeat, as the median over
repeats and pooled over them, the loop's cycle-time median and p99 with and without and their
ratio (with / without); the control thread's own telemetry stage (taking and sending the
snapshot); the writer process's CPU time a cycle; the messages written and dropped; raw and
normalised (``ms * 64 / reference_ms``, the reference measured before and after). The issue's
target: p99 grows by at most 10 %.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
import statistics
import tempfile
import time

import numpy as np

from robotnav.bench import normalised, reference_ms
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
    st = dict(tel.stats()) if tel is not None else {}
    tstage = mission.loop.stages.samples.get("telemetry")
    st["stage_ms"] = tstage.values()[5:] * 1e3 if tstage is not None else np.zeros(0)
    return cycle_ms[5:], st  # the first cycles load numba


def _run_interleaved(sim_s: float, d: pathlib.Path, phase: int, window_s: float = 1.0
                     ) -> tuple[np.ndarray, np.ndarray, dict]:
    """One run whose telemetry is on and off by turns of ``window_s`` simulated seconds: the two
    samples see the same machine load, interleaved finely. ``phase`` 0: on in the even windows, 1:
    in the odd ones (a run of each phase measures every stretch of the route both ways). (cycle ms
    with, cycle ms without, the telemetry's stats.)"""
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
            if int(now / window_s) % 2 == phase:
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
    st = dict(tel.stats())
    tstage = mission.loop.stages.samples.get("telemetry")
    st["stage_ms"] = tstage.values()[5:] * 1e3 if tstage is not None else np.zeros(0)
    return c[mask & keep], c[~mask & keep], st


def _pq(a: np.ndarray) -> tuple[float, float]:
    return (float(np.median(a)), float(np.percentile(a, 99))) if a.size else (0.0, 0.0)


def _pair(on: np.ndarray, off: np.ndarray) -> dict:
    (on50, on99), (off50, off99) = _pq(on), _pq(off)
    return {"cycles_on": int(on.size), "cycles_off": int(off.size),
            "on_ms_p50": round(on50, 3), "on_ms_p99": round(on99, 3),
            "off_ms_p50": round(off50, 3), "off_ms_p99": round(off99, 3),
            "ratio_p50": round(on50 / max(off50, 1e-9), 3), "ratio_p99": round(on99 / max(off99, 1e-9), 3)}


def _median_of(rows: list[dict]) -> dict:
    keys = [k for k in rows[0] if isinstance(rows[0][k], (int, float))]
    return {k: round(statistics.median(float(r[k]) for r in rows), 3) for k in keys}


def run(quick: bool = False) -> dict:
    from robotnav.planning import warm_up

    warm_up()
    load = os.getloadavg()[0]
    ref_before = reference_ms(3)
    sim_s, repeats = (6.0, 3) if quick else (12.0, 5)
    alternate: list[dict] = []
    interleaved: list[dict] = []
    stage: list[np.ndarray] = []
    messages = dropped = failures = 0
    writer_cpu_s = 0.0
    writer_cycles = 0
    pooled: dict[str, list[np.ndarray]] = {"a_on": [], "a_off": [], "i_on": [], "i_off": []}
    with tempfile.TemporaryDirectory(prefix="robotnav-bench-record-") as d:
        for k in range(repeats):  # alternated: both variants see the same drift in the machine's load
            off, _ = _run(sim_s, None)
            on, st = _run(sim_s, pathlib.Path(d))
            alternate.append(_pair(on, off))
            stats = [st]
            ion, ioff = [], []
            for phase in (k % 2, 1 - k % 2):  # both phases: each stretch of the route on and off
                a, b, ist = _run_interleaved(sim_s, pathlib.Path(d), phase)
                ion.append(a)
                ioff.append(b)
                stats.append(ist)
            interleaved.append(_pair(np.concatenate(ion), np.concatenate(ioff)))
            pooled["a_on"].append(on)
            pooled["a_off"].append(off)
            pooled["i_on"].extend(ion)
            pooled["i_off"].extend(ioff)
            for s in stats:
                stage.append(s["stage_ms"])
                messages += int(s.get("messages", 0))
                dropped += int(s.get("dropped", 0))
                failures += int(s.get("writer_failures", 0))
                writer_cpu_s += float(s.get("writer_cpu_s", 0.0))
                writer_cycles += int(s.get("writer_cycles", 0))
    ref_after = reference_ms(3)
    ref = statistics.median([ref_before, ref_after])
    tel_stage = np.concatenate(stage) if stage else np.zeros(0)
    s50, s99 = _pq(tel_stage)
    out: dict = {"scenario": SCENARIO.stem, "sim_s_per_run": sim_s, "repeats": repeats,
                 "alternate": _median_of(alternate), "interleaved": _median_of(interleaved),
                 "alternate_runs": alternate, "interleaved_runs": interleaved,
                 "alternate_pooled": _pair(np.concatenate(pooled["a_on"]), np.concatenate(pooled["a_off"])),
                 "interleaved_pooled": _pair(np.concatenate(pooled["i_on"]), np.concatenate(pooled["i_off"])),
                 "writer_cpu_ms_per_cycle": round(1e3 * writer_cpu_s / max(writer_cycles, 1), 3),
                 "telemetry_stage_ms_p50": round(s50, 4), "telemetry_stage_ms_p99": round(s99, 4),
                 "messages_written": messages, "snapshots_dropped": dropped, "writer_failures": failures,
                 "reference_ms": round(ref, 3), "reference_ms_before": round(ref_before, 3),
                 "reference_ms_after": round(ref_after, 3),
                 "load_average_1min_before": round(load, 2), "load_average_1min_after": round(os.getloadavg()[0], 2)}
    for name in ("alternate", "interleaved", "alternate_pooled", "interleaved_pooled"):
        m = out[name]
        for key in ("on_ms_p50", "on_ms_p99", "off_ms_p50", "off_ms_p99"):
            m[key + "_norm"] = round(normalised(m[key], ref), 3)
    # the old keys (pooled figures were printed before): the alternate runs' medians
    out.update({k: out["alternate"][k] for k in ("on_ms_p50", "on_ms_p99", "off_ms_p50", "off_ms_p99",
                                                 "ratio_p50", "ratio_p99")})

    def line(tag: str, r: dict) -> str:
        return (f"with p50 {r['on_ms_p50']:.2f} / p99 {r['on_ms_p99']:.2f} ms, without p50 {r['off_ms_p50']:.2f} / "
                f"p99 {r['off_ms_p99']:.2f} ms: ratio p50 {r['ratio_p50']:.3f}, p99 {r['ratio_p99']:.3f}")

    print(f"  {repeats} repeats of {sim_s:g} simulated s per variant; reference {ref:.1f} ms (before {ref_before:.1f}, "
          f"after {ref_after:.1f}); load average {load:.1f} -> {out['load_average_1min_after']:.1f}")
    for name, key, rows in (("alternate runs", "alternate", alternate),
                            ("telemetry on/off by turns of 1 s, both phases", "interleaved", interleaved)):
        for i, r in enumerate(rows):
            print(f"    {name}, repeat {i + 1}: {line(name, r)}")
        for tag, m in (("median of repeats", out[key]), ("all repeats pooled", out[key + "_pooled"])):
            print(f"  {name}, {tag}: {line(name, m)} (target p99 <= 1.10)")
            print(f"    normalised: with p50 {m['on_ms_p50_norm']:.2f} / p99 {m['on_ms_p99_norm']:.2f} ms, without "
                  f"p50 {m['off_ms_p50_norm']:.2f} / p99 {m['off_ms_p99_norm']:.2f} ms")
    print(f"  the control thread's telemetry stage (snapshot + send): p50 {s50:.3f} ms, p99 {s99:.3f} ms raw; "
          f"{normalised(s50, ref):.3f} / {normalised(s99, ref):.3f} ms normalised")
    wc = out["writer_cpu_ms_per_cycle"]
    print(f"  the writer process's CPU: {wc:.3f} ms a cycle raw, {normalised(wc, ref):.3f} ms normalised")
    print(f"  {messages} messages written, {dropped} snapshots dropped, {failures} writer failures")
    return out
