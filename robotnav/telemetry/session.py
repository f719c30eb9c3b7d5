"""Wiring telemetry into a run: the stack wrapper, the run's set-up for replay, the CLI options.

``robotnav run``, ``serve`` and ``sim`` call :func:`add_arguments` on their parser and
:func:`options_from_args`; when any sink is asked for (or the black box is on) they tap their
drivers (:func:`robotnav.telemetry.taps.tap_drivers`) before building the stack and hand the loop a
:class:`TappedStack` instead of the stack.
"""

from __future__ import annotations

import pathlib
from typing import Any, Callable, Sequence

import numpy as np

from robotnav.core.types import Pose2D
from robotnav.telemetry import raw
from robotnav.telemetry.options import TelemetryOptions
from robotnav.telemetry.recorder import Telemetry
from robotnav.telemetry.taps import CycleTap, DwaTap, LocalizerTap

META_VERSION = 1


class TappedStack:
    """The stack, as the loop (or the service, or the simulator's harness) sees it: each cycle is
    followed by a telemetry snapshot; mission changes and pose resets are recorded as events;
    everything else is the stack's own."""

    def __init__(self, stack: Any, telemetry: Telemetry, tap: CycleTap,
                 loop_getter: Callable[[], Any] | None = None) -> None:
        self._stack = stack
        self._tel = telemetry
        self._tap = tap
        self._loop_getter = loop_getter
        self._dwa: DwaTap | None = None
        mode: Any = getattr(getattr(stack, "navigator", None), "mode", None)
        ctrl = getattr(mode, "controller", None)
        if mode is not None and ctrl is not None:
            self._dwa = DwaTap(ctrl)
            mode.controller = self._dwa
        self._localizer = LocalizerTap(stack.localizer, tap)
        stack.localizer = self._localizer  # the stack's own estimate is the one recorded

    @property
    def telemetry(self) -> Telemetry:
        return self._tel

    @property
    def stack(self) -> Any:
        return self._stack

    @property
    def localizer(self) -> Any:
        return self._localizer

    def cycle(self, now: float, stages) -> bool:
        tel = self._tel
        if tel.loop is None and self._loop_getter is not None:
            tel.loop = self._loop_getter()
        try:
            keep = self._stack.cycle(now, stages)
        except Exception as e:
            tel.trigger(f"crash: {e!r}", now, force=True)
            raise
        with stages("telemetry"):
            dwa = None
            if self._dwa is not None:
                dwa, self._dwa.last = self._dwa.last, None
            tel.on_cycle(now, self._stack, self._tap.take(), dwa, self._localizer.last_estimate)
        return keep

    def set_mission(self, mission: Any) -> None:
        self._tap.event({"kind": "mission", "goals": goals_json(mission.goals), "loop": bool(mission.loop)})
        self._stack.set_mission(mission)

    def cancel(self) -> None:
        self._tap.event({"kind": "cancel"})
        self._stack.cancel()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stack, name)

    def __setattr__(self, name: str, value: Any) -> None:
        # the wrapper's own state is private; anything else (teleop's manual_twist) is the stack's
        if name.startswith("_"):
            object.__setattr__(self, name, value)
        else:
            setattr(self._stack, name, value)


def goals_json(goals: Sequence[Any]) -> list[list[float | None]]:
    return [[float(g.x), float(g.y), None if g.yaw is None else float(g.yaw)] for g in goals]


def grid_json(grid: Any) -> dict:
    occ = np.asarray(grid.occupied, bool)
    return {"shape": list(occ.shape), "occupied": raw.arr(occ, "u1"),
            "unknown": None if grid.unknown is None else raw.arr(np.asarray(grid.unknown, bool), "u1"),
            "resolution": float(grid.resolution), "origin": raw.pose_dict(grid.origin),
            "unknown_is_occupied": bool(grid.unknown_is_occupied), "name": str(grid.name)}


def grid_from_json(d: dict) -> Any:
    from robotnav.maps.grid import OccupancyGrid

    shape = tuple(int(v) for v in d["shape"])
    occ = raw.unarr(d["occupied"], "u1").reshape(shape).astype(bool)
    unk = None if d.get("unknown") is None else raw.unarr(d["unknown"], "u1").reshape(shape).astype(bool)
    return OccupancyGrid(occ, float(d["resolution"]), Pose2D(*d["origin"]), unk,
                         bool(d["unknown_is_occupied"]), str(d.get("name", "")))


def run_meta(*, cfg: Any, grid: Any, initial_pose: Pose2D, t0: float, goals: Sequence[Any], loop: bool,
             mode: str, deterministic: bool, command: str, extra: dict | None = None,
             config_yaml: str | None = None) -> dict:
    """What ``robotnav replay`` needs to rebuild the stack exactly: the configuration's text, the
    map the stack was given, the initial estimate and its time, the mission, the mode."""
    if config_yaml is None:
        try:
            config_yaml = pathlib.Path(cfg.source).read_text()
        except (OSError, TypeError):
            config_yaml = ""
    m = {"version": META_VERSION, "command": command, "config_source": str(cfg.source),
         "config_yaml": config_yaml, "map": grid_json(grid), "initial_pose": raw.pose_dict(initial_pose),
         "t0": float(t0), "mission": {"goals": goals_json(goals), "loop": bool(loop)}, "mode": str(mode),
         "deterministic": bool(deterministic), "rate_hz": float(cfg.loop.rate_hz)}
    if extra:
        m.update(extra)
    return m


def tap_if_active(opts: TelemetryOptions, drivers: Any) -> tuple[Any, CycleTap | None]:
    """The drivers, tapped when any telemetry sink is on (before the stack is built on them)."""
    if not opts.active:
        return drivers, None
    from robotnav.telemetry.taps import tap_drivers

    tap = CycleTap()
    return tap_drivers(drivers, tap), tap


def attach(opts: TelemetryOptions, tap: CycleTap | None, stack: Any, lc: Any, *, cfg: Any, grid: Any,
           now: Callable[[], float], initial_pose: Pose2D, t0: float, mission: Any, mode: str | None,
           command: str) -> tuple[Any, Telemetry | None]:
    """(what the loop runs: the stack or a :class:`TappedStack`, the telemetry or None). The
    telemetry is started, and registered with the Lifecycle ``lc`` to be closed (its writer process
    finished, a pending black box written) when the run ends, after the drivers."""
    if tap is None:
        return stack, None
    meta = run_meta(cfg=cfg, grid=grid, initial_pose=initial_pose, t0=t0, goals=mission.goals,
                    loop=mission.loop, mode=mode or cfg.navigation.mode, deterministic=False, command=command)
    tel = Telemetry(opts, meta=meta, now=now, grid=grid)
    lc.closing(tel.close, "telemetry")
    tel.start()
    return TappedStack(stack, tel, tap), tel


def default_blackbox_dir(state_dir: pathlib.Path | None) -> pathlib.Path | None:
    return None if state_dir is None else state_dir / "blackbox"
