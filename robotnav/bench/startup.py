"""``robotnav bench startup``: how fast the command line answers and the robot starts, and its memory.

Each repeat launches, as separate processes:

- ``robotnav --version``, ``robotnav --help`` and ``robotnav check-config config/robot.yaml``:
  wall time to exit;
- ``robotnav run --config config/sim.yaml --mission config/missions/lab_patrol.yaml`` (the whole
  stack on simulated drivers, the black box on as on the robot, the numba cache warm): the start,
  read from the process's own log line (``running, S s after the process started``: interpreter
  start, imports, kernels loaded from the cache, the planner and telemetry processes started, up
  to the first control cycle) and the wall time from launch to that line; then, after
  ``HOLD_S`` of running, its memory: the resident set of the ``robotnav run`` process itself and
  the proportional set size (shared pages split between sharers) of it and every process it
  started (the planner, the telemetry writer). Then SIGINT, and the run must stop cleanly.

Printed: medians over the repeats, raw and normalised (x 64 / the heapq A* reference of
``bench planning`` timed in the same run). Memory is not normalised.
"""

from __future__ import annotations

import os
import pathlib
import re
import signal
import statistics
import subprocess
import sys
import time

from robotnav.bench import REFERENCE_TARGET_MS, reference_ms

ROOT = pathlib.Path(__file__).resolve().parents[2]
HOLD_S = 3.0
RUNNING = re.compile(rb"running, ([0-9.]+) s after the process started")


def _robotnav() -> list[str]:
    """This interpreter on the package of this checkout (``-m`` from ``ROOT``: a checkout compared
    with another runs its own code with the same environment)."""
    return [sys.executable, "-m", "robotnav"]


def _wall_s(args: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(_robotnav() + args, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
    return time.perf_counter() - t0


def _descendants(pid: int) -> list[int]:
    """``pid`` and every live process below it (from ``/proc/*/stat``'s parent ids)."""
    parent: dict[int, int] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat", "rb") as f:
                    parent[int(d)] = int(f.read().rsplit(b")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        todo.extend(c for c, pp in parent.items() if pp == p)
    return out


def _kb(pid: int, path: str, key: str) -> int:
    try:
        with open(f"/proc/{pid}/{path}") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def _run_once() -> dict:
    cmd = _robotnav() + ["run", "--config", "config/sim.yaml", "--mission", "config/missions/lab_patrol.yaml"]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    own = wall = None
    assert proc.stderr is not None
    try:
        for line in proc.stderr:
            m = RUNNING.search(line)
            if m:
                wall, own = time.perf_counter() - t0, float(m.group(1))
                break
        if own is None:
            raise RuntimeError(f"robotnav run exited with {proc.wait()} before its first cycle")
        time.sleep(HOLD_S)
        pids = _descendants(proc.pid)
        rss_mb = _kb(proc.pid, "status", "VmRSS") / 1024
        pss_mb = sum(_kb(p, "smaps_rollup", "Pss") for p in pids) / 1024
    finally:
        proc.send_signal(signal.SIGINT)
        rest = proc.stderr.read()
        code = proc.wait()
    if code != 0:
        raise RuntimeError(f"robotnav run: exit status {code} after SIGINT: {rest.decode(errors='replace')[-500:]}")
    return {"start_s": own, "start_wall_s": wall, "rss_mb": rss_mb, "pss_mb": pss_mb, "processes": len(pids)}


def run(quick: bool = False) -> dict:
    if not os.path.exists("/proc/self/smaps_rollup"):
        raise RuntimeError("bench startup needs Linux's /proc")
    repeat = 3 if quick else 5
    ref_before = reference_ms(3)
    subprocess.run(_robotnav() + ["warmup"], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                   check=True)  # the cache the robot's service fills once after installing
    walls: dict[str, list[float]] = {"version": [], "help": [], "check_config": []}
    runs = []
    for _ in range(repeat):
        walls["version"].append(_wall_s(["--version"]))
        walls["help"].append(_wall_s(["--help"]))
        walls["check_config"].append(_wall_s(["check-config", "config/robot.yaml"]))
        runs.append(_run_once())
    ref = statistics.median([ref_before, reference_ms(3)])
    k = REFERENCE_TARGET_MS / ref
    out: dict = {"reference_ms": round(ref, 2), "repeat": repeat}
    print(f"reference (heapq A* on lab 160 x 200): {ref:.1f} ms; normalised = raw x {k:.3f}")
    print(f"{'figure (median of ' + str(repeat) + ')':40s} {'raw':>9s} {'normalised':>11s} target")
    rows = [("version_s", "robotnav --version", statistics.median(walls["version"]), "<= 0.3 s"),
            ("help_s", "robotnav --help", statistics.median(walls["help"]), "<= 0.3 s"),
            ("check_config_s", "robotnav check-config robot.yaml", statistics.median(walls["check_config"]), "<= 1 s"),
            ("run_start_s", "run: process start to first cycle", statistics.median(r["start_s"] for r in runs),
             "<= 2 s"),
            ("run_start_wall_s", "run: launch to first cycle (wall)", statistics.median(r["start_wall_s"] for r in runs),
             "")]
    for key, label, raw, target in rows:
        out[key] = round(raw, 3)
        out[key + "_normalised"] = round(raw * k, 3)
        print(f"{label:40s} {raw:8.2f}s {raw * k:10.2f}s {target}")
    for key, label in (("rss_mb", "run: resident set, robotnav run"),
                       ("pss_mb", "run: proportional set, all its processes")):
        v = statistics.median(r[key] for r in runs)
        out[key] = round(v, 1)
        print(f"{label:40s} {v:7.1f}MB {'':>11s} {'<= 150 MB' if key == 'rss_mb' else ''}")
    out["processes"] = runs[-1]["processes"]
    return out
