"""``loop.split_scan_cycles``: a new scan gets a cycle of its own (scan match, perception) and the
DWA the next one, so no cycle pays for both; without it every cycle runs the navigator."""

from __future__ import annotations

import contextlib
import types

import pytest

from robotnav.control.safety import SafetyDecision
from robotnav.core.types import Pose2D, Twist2D
from robotnav.navigation.navigator import Goal, NavCommand, Status
from robotnav.runtime.stack import MissionPlan, Stack

OK = types.SimpleNamespace(age_s=0.0, ok=True, status="ok")


class _Log:
    def __init__(self):
        self.events: list[tuple[int, str]] = []
        self.cycle = 0

    def add(self, what):
        self.events.append((self.cycle, what))


def _stack(log: _Log, scan_every: list[int], split: bool, defer_layer: bool = False) -> Stack:
    """A stack whose parts record what ran in which cycle; a scan arrives in ``scan_every``."""

    class Lidar:
        def latest_scan(self):
            past = [c for c in scan_every if c <= log.cycle]
            return types.SimpleNamespace(stamp=float(past[-1])) if past else None

        def health(self):
            return OK

    class Motors:
        def latest_state(self):
            return None

        def link_health(self):
            return OK

        def command(self, wheels):
            pass

    class Imu:
        def read_samples(self):
            return []

        def health(self):
            return OK

    class Localizer:
        def on_scan(self, scan):
            log.add(f"scan {scan.stamp:g}")

        def estimate(self, now):
            return types.SimpleNamespace(pose=Pose2D(), twist=Twist2D(), healthy=True, reason="")

    class Perception:
        costmap = costmap_field = None
        due = None

        def update(self, scan, pose, twist, defer_layer=False):
            self.apply_deferred_layer()
            log.add("perception")
            if defer_layer:
                self.due = scan.stamp
            else:
                log.add(f"layer {scan.stamp:g}")
            return types.SimpleNamespace(points_map=None)

        def apply_deferred_layer(self):
            if self.due is not None:
                log.add(f"layer {self.due:g}")
                self.due = None

        def moving_tracks(self, now):
            return []

        def clear_local(self):
            pass

    class Navigator:
        def set_goal(self, goal, now, pose):
            pass

        def step(self, now, pose, velocity, view):
            log.add("dwa")
            return NavCommand(Twist2D(0.1, 0.0, 0.0), Status.DRIVING)

    class Safety:
        last_command = Twist2D()

        def filter(self, twist, *, scan, inputs_fault=""):
            return SafetyDecision(twist, False)

    drivers = types.SimpleNamespace(lidar=Lidar(), imu=Imu(), motors=Motors())
    kin = types.SimpleNamespace(inverse=lambda t: t)
    return Stack(drivers=drivers, localizer=Localizer(), perception=Perception(), navigator=Navigator(),
                 safety=Safety(), kinematics=kin, mission=MissionPlan((Goal(1.0, 0.0),)),
                 scan_timeout_s=1.0, wheel_timeout_s=1.0, static_grid=types.SimpleNamespace(distance=None),
                 split_scan_cycles=split, balance_scan_cycles=defer_layer)


def _run(scan_every, split, cycles=12, defer_layer=False):
    log = _Log()
    stack = _stack(log, scan_every, split, defer_layer)
    for k in range(cycles):
        log.cycle = k
        stack.cycle(0.05 * k, lambda name: contextlib.nullcontext())
    per = {k: [w for c, w in log.events if c == k] for k in range(cycles)}
    return per, stack


@pytest.mark.parametrize("scan_every", [list(range(0, 12, 2)), [0, 1, 2, 3, 7, 8, 11]])
def test_split_cycles_never_run_a_scan_and_the_dwa_together(scan_every):
    per, _ = _run(scan_every, split=True)
    for k, events in per.items():  # a processed scan is the latest one there is (older ones are superseded)
        for w in events:
            if w.startswith("scan"):
                assert float(w.split()[1]) == max(c for c in scan_every if c <= k)
    stamps = [float(w.split()[1]) for k in per for w in per[k] if w.startswith("scan")]
    assert stamps == sorted(set(stamps)) and stamps[-1] >= max(scan_every) - 1
    for k, events in per.items():
        if k == 0:
            continue  # the first cycle has no command to re-issue: it does both
        assert not ({"perception", "dwa"} <= set(events)), (k, events)
        assert "dwa" in events or "perception" in events  # every cycle does one of them
    # a scan is never left waiting longer than one cycle, and the DWA never skips two in a row
    dwa_cycles = [k for k, e in per.items() if "dwa" in e]
    assert max(b - a for a, b in zip(dwa_cycles, dwa_cycles[1:], strict=False)) <= 2


def test_without_split_every_cycle_runs_the_dwa_and_scans_when_they_come():
    scan_every = list(range(0, 12, 2))
    per, _ = _run(scan_every, split=False)
    assert all("dwa" in e for e in per.values())
    assert [k for k, e in per.items() if "perception" in e] == scan_every


def test_a_reissued_command_does_not_repeat_its_status():
    # REACHED must start the next goal once, not again on the re-issue cycle
    log = _Log()
    stack = _stack(log, list(range(0, 12, 2)), split=True)
    stack.navigator.step = lambda *a: (log.add("dwa"), NavCommand(Twist2D(), Status.REACHED))[1]
    stack.mission = MissionPlan((Goal(1.0, 0.0), Goal(2.0, 0.0)), loop=True)
    for k in range(8):
        log.cycle = k
        stack.cycle(0.05 * k, lambda name: contextlib.nullcontext())
    dwa = sum(1 for _, w in log.events if w == "dwa")
    assert stack.goals_started == 1 + dwa


@pytest.mark.parametrize("scan_every", [list(range(0, 12, 2)), [0, 1, 2, 3, 7, 8, 11]])
def test_a_deferred_layer_update_runs_in_the_next_cycle_once_per_scan(scan_every):
    per, _ = _run(scan_every, split=False, defer_layer=True)
    layered = [(k, float(w.split()[1])) for k, e in per.items() for w in e if w.startswith("layer")]
    assert [t for _, t in layered] == scan_every[:-1] or [t for _, t in layered] == scan_every
    for k, t in layered:
        assert k == t + 1  # the cycle after its scan's, whether that one has a scan or not
    assert all("dwa" in e for e in per.values())


def test_without_deferring_a_scan_updates_the_layer_in_its_own_cycle():
    scan_every = list(range(0, 12, 2))
    per, _ = _run(scan_every, split=False)
    assert [k for k, e in per.items() if any(w.startswith("layer") for w in e)] == scan_every
