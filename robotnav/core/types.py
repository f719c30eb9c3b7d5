"""Core value types shared by every layer.

SI units throughout (m, s, rad); ROS frame conventions (x forward, y left, yaw counter-clockwise);
angles wrapped to (-pi, pi]. Timestamps are seconds from the injected clock.
Wheel order everywhere is front-left, front-right, rear-left, rear-right (``WHEEL_ORDER``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

WHEEL_ORDER = ("front_left", "front_right", "rear_left", "rear_right")


def wrap_angle(a):
    """Wrap an angle (scalar or array) to (-pi, pi]."""
    if isinstance(a, (float, int)) or np.ndim(a) == 0:  # (a Python or numpy float without np.ndim's cost)
        w = math.remainder(float(a), 2.0 * math.pi)  # in [-pi, pi]
        return math.pi if w == -math.pi else w
    arr = np.asarray(a, dtype=float)
    wa = np.remainder(arr + np.pi, 2.0 * np.pi) - np.pi  # in [-pi, pi)
    return np.where(wa == -np.pi, np.pi, wa)


def _immutable(a: np.ndarray) -> bool:
    """Read-only and the owner of its data: nothing can change it (short of setflags)."""
    return not a.flags.writeable and a.flags.owndata


def _readonly(a, dtype=float, shape_tail: tuple[int, ...] | None = None) -> np.ndarray:
    """``a`` as a read-only array of ``dtype``: a copy, unless ``a`` already is one that owns its
    data (nothing else can write to it then: a driver's fixed beam angles, shared by every scan)."""
    if type(a) is np.ndarray and a.dtype == dtype and _immutable(a):
        arr = a
    else:
        arr = np.array(a, dtype=dtype, copy=True)
    if shape_tail is not None and arr.shape[1:] != shape_tail:
        raise ValueError(f"expected shape (N, {', '.join(map(str, shape_tail))}), got {arr.shape}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class Pose2D:
    """A pose in the plane: position (m) and yaw (rad, wrapped)."""

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "x", float(self.x))
        object.__setattr__(self, "y", float(self.y))
        object.__setattr__(self, "yaw", wrap_angle(self.yaw))

    def compose(self, other: Pose2D) -> Pose2D:
        """self ⊕ other: ``other`` expressed in self's frame, returned in self's parent frame."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return Pose2D(self.x + c * other.x - s * other.y,
                      self.y + s * other.x + c * other.y,
                      self.yaw + other.yaw)

    def inverse(self) -> Pose2D:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return Pose2D(-c * self.x - s * self.y, s * self.x - c * self.y, -self.yaw)

    def transform_points(self, pts: np.ndarray) -> np.ndarray:
        """Map (N, 2) points from this pose's frame into its parent frame."""
        pts = np.asarray(pts, dtype=float)
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        out = np.empty_like(pts)
        out[:, 0] = self.x + c * pts[:, 0] - s * pts[:, 1]
        out[:, 1] = self.y + s * pts[:, 0] + c * pts[:, 1]
        return out

    def distance_to(self, other: Pose2D) -> float:
        return math.hypot(other.x - self.x, other.y - self.y)

    def as_array(self) -> np.ndarray:
        return np.array([self.x, self.y, self.yaw])


@dataclass(frozen=True)
class Twist2D:
    """Body-frame velocity of a holonomic base: vx forward, vy left (m/s), wz CCW (rad/s)."""

    vx: float = 0.0
    vy: float = 0.0
    wz: float = 0.0

    def __post_init__(self) -> None:
        for name in ("vx", "vy", "wz"):
            object.__setattr__(self, name, float(getattr(self, name)))

    def as_array(self) -> np.ndarray:
        return np.array([self.vx, self.vy, self.wz])

    def is_zero(self, tol: float = 1e-9) -> bool:
        return abs(self.vx) <= tol and abs(self.vy) <= tol and abs(self.wz) <= tol


ZERO_TWIST = Twist2D()


class BeamTrig:
    """cos and sin of a scan's beam angles, computed again only when the angles change (a lidar's
    beam angles are usually the same from one revolution to the next)."""

    def __init__(self) -> None:
        self._angles: np.ndarray | None = None
        self._cs: tuple[np.ndarray, np.ndarray] = (np.zeros(0), np.zeros(0))
        self._seen: np.ndarray | None = None  # the last array checked, if read-only (it cannot change)

    def __call__(self, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if angles is self._seen:
            return self._cs
        a = self._angles
        if a is None or a.shape != angles.shape or not np.array_equal(a, angles):
            self._angles = np.array(angles, dtype=float)
            self._cs = (np.cos(self._angles), np.sin(self._angles))
        self._seen = angles if _immutable(angles) else None
        return self._cs


@dataclass(frozen=True, eq=False)
class LaserScan:
    """One full revolution of a 2-D lidar, in the ``laser`` frame.

    ``angles`` (rad, CCW from the laser's x axis), ``ranges`` (m; invalid beams are NaN/inf/0),
    ``time_offsets`` (s after ``stamp`` at which each beam was measured). ``stamp`` is the time of
    the first beam. ``mount`` is the laser frame's pose in ``base_link``: drivers apply the sensor's
    own conventions (clockwise degrees, upside-down mounting) so that angles are CCW in that frame,
    and consumers map beams to the robot as ``mount ⊕ (r cos a, r sin a)``.
    """

    stamp: float
    angles: np.ndarray
    ranges: np.ndarray
    time_offsets: np.ndarray
    range_min: float = 0.15
    range_max: float = 12.0
    mount: Pose2D = field(default_factory=Pose2D)
    frame: str = "laser"

    def __post_init__(self) -> None:
        for name in ("angles", "ranges", "time_offsets"):
            object.__setattr__(self, name, _readonly(getattr(self, name)))
        n = self.angles.shape
        if self.angles.ndim != 1 or self.ranges.shape != n or self.time_offsets.shape != n:
            raise ValueError(
                f"scan arrays must be 1-D of one length: angles {self.angles.shape}, "
                f"ranges {self.ranges.shape}, time_offsets {self.time_offsets.shape}")

    def __len__(self) -> int:
        return int(self.angles.shape[0])

    def points_base(self, mask: np.ndarray | None = None) -> np.ndarray:
        """Beam endpoints (N, 2) in base_link, ignoring motion during the revolution."""
        m = self.valid_mask() if mask is None else mask
        return self.mount.transform_points(np.stack(self.laser_xy(m), axis=-1))

    def laser_xy(self, sel: np.ndarray, trig: BeamTrig | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Endpoints ``(x, y)`` in the laser frame of the beams ``sel`` (a mask or indices);
        ``trig`` (optional) keeps the beams' cos and sin from one scan to the next."""
        r = self.ranges[sel]
        if trig is None:
            a = self.angles[sel]
            return r * np.cos(a), r * np.sin(a)
        ca, sa = trig(self.angles)
        return r * ca[sel], r * sa[sel]

    def valid_mask(self) -> np.ndarray:
        """Beams with a finite range inside [range_min, range_max] (read-only; computed once per
        scan: the localiser, perception and the safety layer each ask)."""
        m = self.__dict__.get("_valid_mask")
        if m is None:
            r = self.ranges
            with np.errstate(invalid="ignore"):
                m = np.isfinite(r) & (r >= self.range_min) & (r <= self.range_max)
            m.setflags(write=False)
            object.__setattr__(self, "_valid_mask", m)  # the scan is frozen, its arrays read-only
        return m


@dataclass(frozen=True, eq=False)
class ImuSample:
    """One IMU sample in the robot frame: accel (m/s^2), gyro (rad/s), mag (T, or None)."""

    stamp: float
    accel: np.ndarray
    gyro: np.ndarray
    mag: np.ndarray | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "accel", _readonly(self.accel))
        object.__setattr__(self, "gyro", _readonly(self.gyro))
        if self.mag is not None:
            object.__setattr__(self, "mag", _readonly(self.mag))
        for name in ("accel", "gyro") + (("mag",) if self.mag is not None else ()):
            if getattr(self, name).shape != (3,):
                raise ValueError(f"ImuSample.{name} must have 3 components")


@dataclass(frozen=True, eq=False)
class WheelState:
    """Encoder counts (cumulative, signed) and measured wheel speeds (rad/s), in WHEEL_ORDER."""

    stamp: float
    encoder_counts: np.ndarray
    wheel_speeds_radps: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "encoder_counts", _readonly(self.encoder_counts, dtype=np.int64))
        object.__setattr__(self, "wheel_speeds_radps", _readonly(self.wheel_speeds_radps))
        if self.encoder_counts.shape != (4,) or self.wheel_speeds_radps.shape != (4,):
            raise ValueError("WheelState needs 4 encoder counts and 4 wheel speeds")


@dataclass(frozen=True, eq=False)
class Path:
    """A planned path in the ``map`` frame: (N, 2) points in metres, plus its key points."""

    points: np.ndarray
    key_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    frame: str = "map"
    stamp: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "points", _readonly(np.reshape(self.points, (-1, 2))))
        object.__setattr__(self, "key_points", _readonly(np.reshape(self.key_points, (-1, 2))))

    def __len__(self) -> int:
        return int(self.points.shape[0])

    def length_m(self) -> float:
        if len(self) < 2:
            return 0.0
        return float(np.sum(np.hypot(*np.diff(self.points, axis=0).T)))


@dataclass(frozen=True)
class DeviceInfo:
    """What a device says about itself."""

    model: str
    firmware: str = ""
    hardware: str = ""
    serial: str = ""


@dataclass(frozen=True)
class DeviceHealth:
    """A driver's view of its device: usable or not, and why."""

    ok: bool
    stale: bool
    age_s: float | None
    status: str = "ok"
    counters: dict = field(default_factory=dict)
