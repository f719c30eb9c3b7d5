"""The robot as a service (``robotnav serve``): the stack and its control loop, waiting idle for
goals that arrive over a local Unix socket (:mod:`robotnav.runtime.protocol`).

Threads: the control loop runs in the caller's thread and owns the stack; the socket server
(:mod:`robotnav.runtime.socket_server`) has an accept thread and one thread per client. A client
thread never touches the stack: it puts the request on a queue with a future, and the loop
answers every queued request at the start of its next cycle (a bounded number per cycle, each a
constant-time check), so no request can hold up a control cycle. ``wait`` is answered from the
:class:`GoalBook` without the loop.

Each cycle also tells systemd how things are (:mod:`robotnav.runtime.notify`): ``READY=1`` once the
drivers are open and delivering and localisation is healthy (or the pose is still unknown: that is
a status, and the service is ready to be told it); ``WATCHDOG=1`` only while cycles meet their
deadline and the lidar and the wheel state are fresh, so a stalled loop or a dead sensor ends in a
restart by the watchdog; ``STATUS=`` a one-line summary; ``STOPPING=1`` on the way out.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import json
import logging
import math
import os
import pathlib
import queue
from typing import Any, Callable

import numpy as np

from robotnav.core.errors import GoalOccupied, NoPath, OutsideMap, PlanningError, StartOccupied
from robotnav.core.types import Pose2D, Twist2D
from robotnav.navigation.navigator import Goal, Status
from robotnav.runtime import protocol
from robotnav.runtime.goal_check import GoalCheck
from robotnav.runtime.loop import ControlLoop, StopEvent
from robotnav.runtime.notify import Notifier
from robotnav.runtime.socket_server import GoalBook, Task
from robotnav.runtime.stack import MissionPlan, Stack
from robotnav.teleop.lease import TeleopLease
from robotnav.teleop.obstacle import nearest_obstacle

log = logging.getLogger(__name__)

MAX_REQUESTS_PER_CYCLE = 32
STATUS_PERIOD_S = 1.0


# ------------------------------------------------------------------------------------------------
# the service
def _number(req: dict, key: str, *, optional: bool = False) -> float | None:
    v = req.get(key)
    if v is None and optional:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"{req.get('cmd')}: {key}: expected a finite number, got {json.dumps(v)}")
    return float(v)


@dataclasses.dataclass(frozen=True)
class StatePaths:
    """Where the last pose is kept between runs (``$STATE_DIRECTORY`` under systemd)."""

    state_dir: pathlib.Path | None

    @property
    def pose_file(self) -> pathlib.Path | None:
        return None if self.state_dir is None else self.state_dir / "last_pose.json"

    def load_pose(self, map_path: str) -> Pose2D | None:
        f = self.pose_file
        if f is None or not f.exists():
            return None
        try:
            d = json.loads(f.read_text())
            if d.get("map") != map_path:
                log.info("last pose in %s is for another map (%s): not used", f, d.get("map"))
                return None
            pose = Pose2D(float(d["x"]), float(d["y"]), float(d["yaw"]))
        except (OSError, ValueError, KeyError, TypeError) as e:
            log.warning("last pose in %s unreadable (%s): not used", f, e)
            return None
        return pose

    def save_pose(self, pose: Pose2D, map_path: str) -> None:
        f = self.pose_file
        if f is None:
            return
        try:
            f.parent.mkdir(parents=True, exist_ok=True)
            tmp = f.with_suffix(".tmp")
            tmp.write_text(json.dumps({"x": pose.x, "y": pose.y, "yaw": pose.yaw, "map": map_path}))
            tmp.replace(f)
        except OSError as e:
            log.warning("could not save the last pose to %s: %s", f, e)


class Service:
    """The loop body: answers queued requests, runs the stack's cycle, reports to systemd."""

    def __init__(self, *, stack: Stack, clock, rate_hz: float, goal_check: GoalCheck,
                 notifier: Notifier, map_path: str, pose_known: bool,
                 timings_kept: int | None = 1200, stop: StopEvent | None = None,
                 localise: Callable[[float], None] | None = None) -> None:
        self.stack = stack
        self.clock = clock
        self.loop = ControlLoop(clock, self, rate_hz, history=timings_kept, stop=stop, freeze_gc=True)
        self.goal_check = goal_check
        self.notifier = notifier
        self.map_path = map_path
        self.pose_known = pose_known
        self.localise = localise  # starts a global localisation (robotnav pose --global)
        self._was_localising = False
        self.rate_hz = rate_hz
        self.book = GoalBook()
        self.requests: queue.SimpleQueue[tuple[dict, concurrent.futures.Future]] = queue.SimpleQueue()
        self.estop = False
        self.ready = False
        self.t_start = clock.now()
        self._task: Task | None = None
        self._last_watchdog = -math.inf
        self._last_status_t = -math.inf
        self._overruns_seen = 0
        self._on_time = True
        self._last_fault = ""
        self.teleop: TeleopLease | None = None  # a teleop client drives: navigation is paused

    # the client threads' side ---------------------------------------------------------------
    def submit(self, req: dict) -> concurrent.futures.Future:
        fut: concurrent.futures.Future = concurrent.futures.Future()
        self.requests.put((req, fut))
        return fut

    # the loop's side -------------------------------------------------------------------------
    def cycle(self, now: float, stages) -> bool:
        with stages("requests"):
            self._drain(now)
            self._teleop_tick(now)
        self.stack.cycle(now, stages)
        self._after_cycle(now)
        return True

    def _drain(self, now: float) -> None:
        for _ in range(MAX_REQUESTS_PER_CYCLE):
            try:
                req, fut = self.requests.get_nowait()
            except queue.Empty:
                return
            if not fut.set_running_or_notify_cancel():
                continue  # the client gave up waiting
            try:
                reply = self.handle(req, now)
            except Exception as e:  # a bug in a handler must not take the robot down
                log.exception("request %r failed", req.get("cmd"))
                reply = protocol.error("bad_request", f"internal error: {e!r}")
            fut.set_result(reply)

    def fail_pending(self) -> None:
        """On the way out: every request still queued is answered 'unavailable'."""
        while True:
            try:
                _req, fut = self.requests.get_nowait()
            except queue.Empty:
                return
            if fut.set_running_or_notify_cancel():
                fut.set_result(protocol.error("unavailable", "the service is stopping"))

    def handle(self, req: dict, now: float) -> dict:
        handler = getattr(self, f"_cmd_{req.get('cmd')}", None)
        if handler is None:
            return protocol.error("bad_request", f"unknown command {req.get('cmd')!r}")
        try:
            return handler(req, now)
        except ValueError as e:
            return protocol.error("bad_request", str(e))
        except OutsideMap as e:
            return protocol.error("outside_map", str(e))
        except (GoalOccupied, StartOccupied) as e:
            return protocol.error("occupied", str(e))
        except NoPath as e:
            return protocol.error("no_path", str(e))
        except PlanningError as e:
            return protocol.error("no_path", str(e))

    def _robot_xy(self, now: float) -> tuple[float, float]:
        p = self.stack.localizer.estimate(now).pose
        return (p.x, p.y)

    def _accepting_goals(self) -> dict | None:
        if self.estop:
            return protocol.error("estop", "e-stop is latched: `robotnav resume` first")
        if self.teleop is not None:
            return protocol.error("busy", "teleop is driving the robot: goals are refused until it ends")
        if self.stack.global_loc is not None:
            return protocol.error("pose_unknown", "the robot is still finding itself on the map (`robotnav status`)")
        if not self.pose_known:
            return protocol.error("pose_unknown", "the robot's pose is unknown: set it with `robotnav pose X Y YAW` "
                                                  "or find it with `robotnav pose --global`")
        return None

    def _start_task(self, goals: tuple[Goal, ...], loop: bool, now: float) -> Task:
        task = self.book.start(goals, loop)
        if self._task is not None:
            log.info("goal %d cancelled: replaced by goal %d", self._task.id, task.id)
            self.book.end(self._task, "cancelled", f"replaced by goal {task.id}")
        self._task = task
        self.stack.set_mission(MissionPlan(goals, loop))
        log.info("goal %d: %s%s", task.id, ", ".join(f"({g.x:g}, {g.y:g})" for g in goals),
                 " (loop)" if loop else "")
        return task

    def _end_task(self, outcome: str, reason: str) -> Task | None:
        task, self._task = self._task, None
        if task is not None:
            log.info("goal %d %s%s", task.id, outcome, f": {reason}" if reason else "")
            self.book.end(task, outcome, reason)
        self.stack.cancel()
        return task

    def _cmd_status(self, req: dict, now: float) -> dict:
        return {"ok": True, "status": self.status(now)}

    def _cmd_goto(self, req: dict, now: float) -> dict:
        x, y = _number(req, "x"), _number(req, "y")
        yaw = _number(req, "yaw", optional=True)
        assert x is not None and y is not None
        refused = self._accepting_goals()
        if refused:
            return refused
        self.goal_check.check_goal((x, y), self._robot_xy(now))
        task = self._start_task((Goal(x, y, yaw),), False, now)
        return {"ok": True, "goal": task.as_dict()}

    def _cmd_mission(self, req: dict, now: float) -> dict:
        wps = req.get("waypoints")
        if not isinstance(wps, list) or not wps:
            raise ValueError("mission: waypoints: expected a non-empty list of [x, y] or [x, y, yaw]")
        loop = req.get("loop", False)
        if not isinstance(loop, bool):
            raise ValueError("mission: loop: expected true or false")
        mission_map = req.get("map")
        if mission_map is not None and os.path.realpath(str(mission_map)) != os.path.realpath(self.map_path):
            raise ValueError(f"mission: map: it is for {mission_map}, the service runs {self.map_path}")
        goals = []
        for i, w in enumerate(wps):
            if not isinstance(w, list) or len(w) not in (2, 3):
                raise ValueError(f"mission: waypoints[{i}]: expected [x, y] or [x, y, yaw]")
            fields = {"cmd": "mission", **{f"waypoints[{i}][{k}]": v for k, v in enumerate(w)}}
            xs = [float(_number(fields, f"waypoints[{i}][{k}]") or 0.0) for k in range(len(w))]
            goals.append(Goal(xs[0], xs[1], xs[2] if len(xs) > 2 else None))
        refused = self._accepting_goals()
        if refused:
            return refused
        robot = self._robot_xy(now)
        for i, g in enumerate(goals):
            try:
                self.goal_check.check_goal((g.x, g.y), robot)
            except PlanningError as e:
                raise type(e)(f"waypoint {i + 1}: {e}") from None
        task = self._start_task(tuple(goals), loop, now)
        return {"ok": True, "goal": task.as_dict()}

    def _cmd_cancel(self, req: dict, now: float) -> dict:
        task = self._end_task("cancelled", "cancelled by request") if self._task else None
        self.stack.stop_motors()
        return {"ok": True, "cancelled": None if task is None else task.id}

    def _cmd_pose(self, req: dict, now: float) -> dict:
        x, y, yaw = _number(req, "x"), _number(req, "y"), _number(req, "yaw")
        assert x is not None and y is not None and yaw is not None
        self.goal_check.check_pose((x, y))
        if self._task is not None:
            self._end_task("cancelled", "the pose was reset")
        pose = Pose2D(x, y, yaw)
        self.stack.close_global_localisation()  # the operator's word ends a search in progress
        self.stack.localizer.reset(pose, now)
        self.pose_known = True
        log.info("pose set to (%.2f, %.2f, %.2f)", x, y, yaw)
        return {"ok": True, "pose": {"x": pose.x, "y": pose.y, "yaw": pose.yaw}}

    def _cmd_localise(self, req: dict, now: float) -> dict:
        """``robotnav pose --global``: find the pose on the map, turning in place."""
        if self.estop:
            return protocol.error("estop", "e-stop is latched: `robotnav resume` first")
        if self.localise is None:
            return protocol.error("bad_request", "global localisation is not available in this service")
        if self.teleop is not None:
            return protocol.error("busy", "teleop is driving the robot: global localisation waits until it ends")
        if self._task is not None:
            self._end_task("cancelled", "global localisation")
        self.localise(now)
        log.info("global localisation started")
        return {"ok": True, "localising": True}

    def _cmd_estop(self, req: dict, now: float) -> dict:
        self._end_teleop("e-stop")
        if self._task is not None:
            self._end_task("cancelled", "e-stop")
        self.estop = True
        self.stack.cancel()
        self.stack.stop_motors()
        hw = getattr(self.stack.motors, "estop", None)  # the MCU latches its own e-stop too
        if callable(hw):
            try:
                hw("host: robotnav estop")
            except Exception as e:
                log.warning("motor controller e-stop failed: %s", e)
        log.warning("e-stop latched by request")
        return {"ok": True, "estop": True}

    def _cmd_resume(self, req: dict, now: float) -> dict:
        was = self.estop
        self.estop = False
        clear = getattr(self.stack.motors, "clear_faults", None)
        if was and callable(clear):
            try:
                clear(["estop"])
            except Exception as e:
                log.warning("motor controller did not clear its e-stop: %s", e)
        if was:
            log.info("e-stop cleared by request")
        return {"ok": True, "estop": False, "was_latched": was}

    # teleop ----------------------------------------------------------------------------------
    def _cmd_teleop(self, req: dict, now: float) -> dict:
        """A teleop client's command: the first takes the robot over (the current goal is
        cancelled, goals are refused meanwhile); each one holds for the lease's deadman."""
        session = req.get("session")
        if not isinstance(session, str) or not 0 < len(session) <= 64:
            raise ValueError("teleop: session: expected a string of 1 to 64 characters")
        vx, vy, wz = (float(_number(req, k) or 0.0) for k in ("vx", "vy", "wz"))
        if self.estop:
            return protocol.error("estop", "e-stop is latched: `robotnav resume` first")
        lease = self.teleop
        if lease is not None and lease.session != session:
            return protocol.error("busy", f"teleop session {lease.session} is driving the robot")
        if lease is None:
            lease = self.teleop = TeleopLease(session, now)
            if self._task is not None:
                self._end_task("cancelled", "teleop took over")
            if self.stack.global_loc is not None:
                self.stack.close_global_localisation()
                log.info("teleop %s: the global localisation in progress is cancelled", session)
            log.info("teleop %s: took over (navigation paused)", session)
        lease.update(Twist2D(vx, vy, wz), now)
        self.stack.manual_twist = lease.command(now)
        return {"ok": True, "teleop": self.teleop_view(now)}

    def _cmd_teleop_end(self, req: dict, now: float) -> dict:
        lease = self.teleop
        if lease is None or req.get("session") not in (None, lease.session):
            return {"ok": True, "ended": False}
        self._end_teleop("ended by the client")
        return {"ok": True, "ended": True}

    def _teleop_tick(self, now: float) -> None:
        """The lease's deadman (zero velocity) and its end when the client has gone silent."""
        lease = self.teleop
        if lease is None:
            return
        if lease.lost(now):
            self._end_teleop(f"no message for {lease.silent_s(now):.2f} s (connection lost)")
        else:
            self.stack.manual_twist = lease.command(now)

    def _end_teleop(self, why: str) -> None:
        lease, self.teleop = self.teleop, None
        if lease is None:
            return
        self.stack.manual_twist = None
        # idle: the navigator's zero twist from the next cycle, braking at the safety layer's
        # limits (as the deadman does); no goal to resume, the robot stays where teleop left it
        self.stack.cancel()
        log.info("teleop %s ended (%s): stopping", lease.session, why)

    def teleop_view(self, now: float) -> dict:
        """What a teleop client shows: what was sent, why not more, where, the nearest obstacle."""
        st = self.stack
        est = st.localizer.estimate(now)
        sent = st.safety.last_command
        rec = st.last_record
        near = nearest_obstacle(st.scan)
        return {"sent": {"vx": sent.vx, "vy": sent.vy, "wz": sent.wz},
                "safety_cause": rec.safety_cause if rec is not None else "",
                "pose": {"x": est.pose.x, "y": est.pose.y, "yaw": est.pose.yaw} if self.pose_known else None,
                "localisation": "localisation ok" if est.healthy else f"localisation: {est.reason}",
                "nearest": None if near is None else near.as_dict(),
                "lease": None if self.teleop is None else self.teleop.as_dict(now)}

    # after each cycle ------------------------------------------------------------------------
    def _after_cycle(self, now: float) -> None:
        st = self.stack
        localising = st.global_loc is not None
        if self._was_localising and not localising:
            if st.global_result.startswith("converged"):
                self.pose_known = True
            log.info("global localisation %s", st.global_result)
        self._was_localising = localising
        if self._task is not None and st.finished:
            outcome = st.outcome
            if outcome == "reached":
                self._end_task("reached", "")
            else:
                self._end_task("failed", outcome.removeprefix("failed: "))
        if self.estop:
            st.stop_motors()
        overruns = self.loop.overruns
        self._on_time = overruns == self._overruns_seen
        self._overruns_seen = overruns
        fault = self.input_fault()
        if fault != self._last_fault:
            if fault and self.ready:
                log.warning("watchdog pings withheld: %s", fault)
            elif self._last_fault and self.ready:
                log.info("sensors fresh again: watchdog pings resume")
            self._last_fault = fault
        if not self.ready and not fault:
            est = st.localizer.estimate(now)
            if est.healthy or not self.pose_known:
                self.ready = True
                self.notifier.ready(self.summary(now))
                log.info("ready: %s", self.summary(now))
        if self.ready and not fault and self._on_time:
            interval = self.notifier.watchdog_interval_s or 1.0
            if now - self._last_watchdog >= interval:
                self._last_watchdog = now
                self.notifier.watchdog()
        if now - self._last_status_t >= STATUS_PERIOD_S:
            self._last_status_t = now
            self.notifier.status(self.summary(now))

    def input_fault(self) -> str:
        """Why the sensors are not fresh ('' when they are): the watchdog's condition."""
        h = self.stack.lidar.health()
        if not h.ok:
            return f"lidar: {h.status}"
        h = self.stack.motors.link_health()
        if not h.ok:
            return f"wheel state: {h.status}"
        return ""

    # status ----------------------------------------------------------------------------------
    def state_name(self, now: float) -> str:
        if self.estop:
            return "e-stop"
        if self.teleop is not None:
            return "teleop"
        if self.input_fault() and self.ready:
            return "fault"
        if not self.ready:
            return "starting"
        if self.stack.global_loc is not None:
            return "localising"
        if self._task is None:
            return "idle"
        nav = self.stack.navigator.status
        if nav is Status.RECOVERING:
            return "recovering"
        rec = self.stack.last_record
        if rec is not None and rec.safety_cause:
            return "stopped"
        return "navigating"

    def _current_goal(self) -> tuple[Goal | None, int]:
        """The active task's current waypoint and its index (the first before the stack takes it)."""
        if self._task is None or not self._task.goals:
            return None, -1
        i = min(max(self.stack.goal_index, 0), len(self._task.goals) - 1)
        return self._task.goals[i], i

    def summary(self, now: float) -> str:
        """The one-line STATUS= for systemctl."""
        p = self.stack.estimated_pose
        where = "pose unknown" if not self.pose_known or p is None else f"at ({p.x:.2f}, {p.y:.2f})"
        state = self.state_name(now)
        line = f"{state}, {where}"
        g, _i = self._current_goal()
        if self._task is not None and g is not None:
            line += f", goal {self._task.id} ({g.x:g}, {g.y:g})"
        fault = self.input_fault()
        if fault:
            line += f"; {fault}"
        return line

    def status(self, now: float) -> dict:
        st = self.stack
        est = st.localizer.estimate(now)
        p, tw = est.pose, est.twist
        goal = None
        g, i = self._current_goal()
        if self._task is not None and g is not None:
            goal = {"id": self._task.id, "x": g.x, "y": g.y, "yaw": g.yaw,
                    "distance_m": math.hypot(g.x - p.x, g.y - p.y),
                    "waypoint": i + 1, "waypoints": len(self._task.goals), "loop": self._task.loop}
        last = self.book.last_ended()
        rep = self.loop.report()
        drivers = {}
        for name, h in (("lidar", st.lidar.health()), ("imu", st.imu.health()),
                        ("motors", st.motors.link_health())):
            drivers[name] = {"ok": h.ok, "status": h.status,
                             "age_s": None if h.age_s is None else round(h.age_s, 4),
                             "counters": dict(h.counters)}
        rec = st.last_record
        return {
            "state": self.state_name(now),
            "pose": {"x": p.x, "y": p.y, "yaw": p.yaw, "known": self.pose_known},
            "covariance_xy_yaw": np.asarray(est.cov)[:3, :3].tolist(),
            "localization": {"healthy": est.healthy, "reason": est.reason,
                             "global": {"active": st.global_loc is not None,
                                        "status": (st.global_loc.describe() if st.global_loc is not None
                                                   else st.global_result)}},
            "goal": goal,
            "last_goal": None if last is None else last.as_dict(),
            "speed": {"vx_mps": tw.vx, "vy_mps": tw.vy, "wz_radps": tw.wz},
            "navigator": {"status": st.navigator.status.value, "reason": st.navigator.reason,
                          "counters": dict(st.navigator.counters)},
            "drivers": drivers,
            "safety": {"cause": rec.safety_cause if rec is not None else "",
                       "stops": st.safety.stop_counts()},
            "loop": {"rate_hz": self.rate_hz, "cycles": self.loop.cycles, "overruns": rep.overruns,
                     "cycle_ms_p50": rep.cycle_ms_p50, "cycle_ms_p99": rep.cycle_ms_p99},
            "estop": self.estop,
            "teleop": None if self.teleop is None else self.teleop.as_dict(now),
            "map": self.map_path,
            "uptime_s": now - self.t_start,
        }

    # shutdown --------------------------------------------------------------------------------
    def final_pose(self, now: float) -> Pose2D | None:
        """The pose worth saving on a clean stop: known and healthy."""
        if not self.pose_known:
            return None
        est = self.stack.localizer.estimate(now)
        return est.pose if est.healthy else None


def service_summary_for_log(status: dict[str, Any]) -> str:
    """One log line at the end of ``robotnav serve``."""
    lp = status["loop"]
    return (f"{lp['cycles']} cycles, p50 {lp['cycle_ms_p50']:.2f} ms, p99 {lp['cycle_ms_p99']:.2f} ms, "
            f"{lp['overruns']} overruns, safety stops {status['safety']['stops']}")
