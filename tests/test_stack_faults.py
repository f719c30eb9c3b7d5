"""A stale sensor makes the robot stop safely, the log says why, and motion resumes after."""

import dataclasses
import logging
import pathlib

import numpy as np

from robotnav.config import load_config
from robotnav.core.types import DeviceHealth
from robotnav.runtime.sim_harness import Mission
from robotnav.runtime.wiring import build_sim_stack
from robotnav.sim.scenario import load_scenario

ROOT = pathlib.Path(__file__).resolve().parents[1]


class SilentLidar:
    """The simulated lidar, gone silent between t_cut and t_back (a pulled USB cable)."""

    def __init__(self, lidar, clock, t_cut, t_back):
        self._lidar, self._clock, self.t_cut, self.t_back = lidar, clock, t_cut, t_back
        self._frozen = None

    def __getattr__(self, name):
        return getattr(self._lidar, name)

    def _silent(self):
        return self.t_cut <= self._clock.now() < self.t_back

    def latest_scan(self):
        if self._silent():
            return self._frozen
        self._frozen = self._lidar.latest_scan()
        return self._frozen

    def health(self):
        if self._silent():
            age = self._clock.now() - self.t_cut
            return DeviceHealth(ok=False, stale=True, age_s=age, status=f"stale: no data for {age:.2f} s")
        return self._lidar.health()


def test_lidar_silence_stops_the_robot_and_motion_resumes(tmp_path, caplog):
    p = tmp_path / "s.yaml"
    p.write_text(f"map: {ROOT / 'config/maps/lab.yaml'}\nstart: [1.0, 1.0, 0.0]\ngoal: [6.0, 1.6]\n"
                 "time_limit_s: 40\nseed: 3\n")
    cfg = load_config(ROOT / "config/sim.yaml")
    m = Mission(cfg, load_scenario(p, cfg.geometry.footprint_radius_m))

    def factory(ctx):
        return build_sim_stack(dataclasses.replace(ctx, lidar=SilentLidar(ctx.lidar, ctx.clock, 3.0, 6.0)))

    with caplog.at_level(logging.WARNING):
        r = m.run(factory)
    tr = m.recorder.trace()
    t, xy = tr["t"], tr["true_pose"][:, :2]
    during = (t >= 3.0 + cfg.safety.scan_timeout_s + 0.2) & (t < 6.0)
    moved = np.hypot(*(xy[during][-1] - xy[during][0]))
    assert moved < 0.01  # stopped while the lidar was silent
    assert "safety stop: lidar stale" in caplog.text
    assert r["safety_stop_causes"].get("lidar stale") == 1
    assert r["reached"] and r["collisions"] == 0  # and it carried on once scans were back
