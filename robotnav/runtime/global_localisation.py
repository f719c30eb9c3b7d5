"""Finding the robot on its map when its pose is unknown, inside the control loop.

:class:`GlobalLocalisation` turns the robot slowly in place and hands each new scan, with the
odometry pose at its time, to :class:`robotnav.localization.global_loc.GlobalLocalizer`. The
search is costly (the first scan scores every free position and heading; each later one re-matches
a dozen hypotheses: tens of ms on the Pi), so on the robot it runs on a worker thread behind a
one-slot mailbox: the control cycle only posts the newest scan and reads the newest status, and a
scan that arrives while the worker is busy replaces the waiting one (counted in ``dropped``). With
``threaded=False`` (the simulator, tests) the update runs inline and the outcome is deterministic.

The odometry is the localiser's estimated twist integrated cycle by cycle: while the pose is
unknown the EKF's position is meaningless, but its velocity (wheels and gyro) is not. Each scan is
de-skewed for the turn during its revolution. When the search converges, the pose found for the
scan is carried forward by the odometry since that scan: that is the pose handed to the EKF.

The session ends ``converged`` (the pose), ``ambiguous`` (several places fit alike: the rivals are
reported, no pose is claimed) or ``failed`` (nothing fits, or no scan within the time limit).
"""

from __future__ import annotations

import queue
import threading

import numpy as np

from robotnav.core.types import LaserScan, Pose2D, Twist2D
from robotnav.localization.global_loc import GlobalLocalizer, GlobalLocParams, GlobalStatus

DONE = ("converged", "ambiguous", "failed")


def deskewed_points(scan: LaserScan, wz_radps: float) -> np.ndarray:
    """The scan's endpoints in base_link at its mid-revolution time, corrected for turning at
    ``wz_radps`` during the revolution (the translation of a robot turning in place is nil)."""
    mask = scan.valid_mask()
    pts = scan.points_base(mask)
    offs = np.asarray(scan.time_offsets, dtype=float)
    if len(offs) != len(scan.ranges) or not len(pts):
        return pts
    offs = offs[mask]
    dt = offs - 0.5 * (float(offs.min()) + float(offs.max()))
    a = wz_radps * dt
    c, s = np.cos(a), np.sin(a)
    return np.stack([c * pts[:, 0] - s * pts[:, 1], s * pts[:, 0] + c * pts[:, 1]], axis=1)


class GlobalLocalisation:
    def __init__(self, grid, params: GlobalLocParams, *, threaded: bool, t_start: float) -> None:
        self.params = params
        self._gl = GlobalLocalizer(grid, params)
        self._threaded = threaded
        self.t_start = float(t_start)
        self._odom = Pose2D()
        self._last_t: float | None = None
        self._lock = threading.Lock()
        self._status = GlobalStatus("localising", None, 0.0, (), 0)
        self._status_odom = Pose2D()   # the odometry pose of the scan the status is for
        self.dropped = 0
        self.timed_out = False
        self._mailbox: queue.Queue[tuple[np.ndarray, Pose2D, tuple[float, float]] | None] = queue.Queue(maxsize=1)
        self._worker: threading.Thread | None = None
        if threaded:
            self._worker = threading.Thread(target=self._work, name="global-localisation", daemon=True)
            self._worker.start()

    # the control cycle's side -----------------------------------------------------------------
    def on_cycle(self, now: float, twist: Twist2D, scan: LaserScan | None) -> None:
        """Integrate the odometry to ``now``; post ``scan`` (a new one, or None)."""
        if self._last_t is not None:
            dt = max(0.0, now - self._last_t)
            self._odom = self._odom.compose(Pose2D(twist.vx * dt, twist.vy * dt, twist.wz * dt))
        self._last_t = now
        if now - self.t_start > self.params.time_limit_s and self.state not in DONE:
            self.timed_out = True
        if scan is None or self.state in DONE:
            return
        # the odometry pose at the scan's mid-revolution time (the time its de-skewed points are for)
        offs = np.asarray(scan.time_offsets, dtype=float)
        t_mid = float(scan.stamp) + (0.5 * (float(offs.min()) + float(offs.max())) if len(offs) else 0.0)
        lag = min(max(now - t_mid, 0.0), 1.0)
        back = Pose2D(-twist.vx * lag, -twist.vy * lag, -twist.wz * lag)
        item = (deskewed_points(scan, twist.wz), self._odom.compose(back), (scan.mount.x, scan.mount.y))
        if not self._threaded:
            self._update(*item)
            return
        try:
            self._mailbox.put_nowait(item)
        except queue.Full:
            try:
                self._mailbox.get_nowait()
                self.dropped += 1
            except queue.Empty:
                pass
            self._mailbox.put_nowait(item)

    @property
    def state(self) -> str:
        with self._lock:
            st = self._status.state
        if st not in DONE and self.timed_out:
            return "failed"
        return st

    @property
    def status(self) -> GlobalStatus:
        with self._lock:
            return self._status

    def twist(self) -> Twist2D:
        """What the base should do: turn slowly while localising, stand still once done."""
        if self.state in DONE:
            return Twist2D()
        return Twist2D(0.0, 0.0, self.params.spin_wz_radps)

    def pose_now(self) -> Pose2D | None:
        """The converged pose carried to the latest cycle by the odometry since its scan."""
        with self._lock:
            st, odom_then = self._status, self._status_odom
        if st.state != "converged" or st.pose is None:
            return None
        return st.pose.compose(odom_then.inverse().compose(self._odom))

    def describe(self) -> str:
        st = self.status
        state = self.state
        if state == "converged" and st.pose is not None:
            p = self.pose_now() or st.pose
            return f"converged at ({p.x:.2f}, {p.y:.2f}, {p.yaw:.2f}) after {st.scans} scans, fit {st.fit:.2f}"
        if state == "ambiguous":
            places = ", ".join(f"({q.x:.2f}, {q.y:.2f})" for q in ((st.pose,) + st.rivals)[:4] if q is not None)
            return f"ambiguous: {1 + len(st.rivals)} places fit alike ({places})"
        if state == "failed":
            why = "no scan fitted the map" if not self.timed_out else \
                f"not converged within {self.params.time_limit_s:g} s"
            return f"failed: {why}"
        return f"localising: {st.scans} scans"

    def close(self) -> None:
        if self._worker is not None:
            try:
                self._mailbox.get_nowait()
            except queue.Empty:
                pass
            self._mailbox.put(None)
            self._worker.join(timeout=5.0)
            self._worker = None

    # the worker's side ------------------------------------------------------------------------
    def _work(self) -> None:
        while True:
            item = self._mailbox.get()
            if item is None:
                return
            self._update(*item)
            if self._status.state in DONE:
                return

    def _update(self, points: np.ndarray, odom: Pose2D, sensor: tuple[float, float]) -> None:
        st = self._gl.update(points, odom, sensor)   # the beams start at the lidar
        with self._lock:
            self._status, self._status_odom = st, odom
