#!/usr/bin/env python3
"""How much better the stack navigates with the calibration file the tools write.

A simulated robot whose wheels are 3 % larger than the config says and whose lidar is turned by
2 degrees (``sim.truth``) is calibrated (``robotnav calibrate odometry`` and ``lidar``, one file),
then a scenario is run with and without that file, for a few seeds: localisation RMSE (position,
yaw), the end error and the time to the goal. Also with scan matching off (odometry alone), where
the wheel radius shows most. Everything on the simulated clock.

    python tools/calibration_benefit.py [--scenario lab_static] [--seeds 3] [--radius-error 0.03]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import pathlib
import statistics
import sys
import tempfile

import yaml

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from robotnav.cli import main  # noqa: E402

KEYS = ("loc_rmse_m", "loc_yaw_rmse_rad", "end_error_m", "time_s", "reached")


def _quiet(argv: list[str]) -> int:
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        return main(["--log-level", "error", *argv])


def _config(base: dict, path: pathlib.Path, **sections) -> pathlib.Path:
    data = json.loads(json.dumps(base))
    for k, v in sections.items():
        if isinstance(v, dict) and isinstance(data.get(k), dict):
            data[k].update(v)
        else:
            data[k] = v
    path.write_text(yaml.safe_dump(data))
    return path


def _run(cfg: pathlib.Path, scenario: str, seed: int, out: pathlib.Path) -> dict:
    rc = _quiet(["sim", scenario, "--config", str(cfg), "--seed", str(seed), "--json", str(out)])
    if rc not in (0, 1):
        raise SystemExit(f"robotnav sim exited {rc}")
    return json.loads(out.read_text())


def main_() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="lab_static")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--radius-error", type=float, default=0.03)
    ap.add_argument("--yaw-error-deg", type=float, default=2.0)
    args = ap.parse_args()
    base = yaml.safe_load((ROOT / "config" / "sim.yaml").read_text())
    r0 = base["geometry"]["wheel_radius_m"]
    truth = {"wheel_radius_m": r0 * (1 + args.radius_error), "lidar_mount_yaw_rad": math.radians(args.yaw_error_deg)}
    with tempfile.TemporaryDirectory() as tmp:
        d = pathlib.Path(tmp)
        sim = dict(base["sim"], truth=truth)
        wrong = _config(base, d / "wrong.yaml", sim=sim)
        cal = d / "calibration.yaml"
        for tool in ("odometry", "lidar"):
            rc = _quiet(["calibrate", tool, "--config", str(wrong), "--map", "lab", "--initial-pose", "1.5", "1.5", "0",
                         "--out", str(cal)])
            if rc != 0:
                raise SystemExit(f"robotnav calibrate {tool} exited {rc}")
        est = yaml.safe_load(cal.read_text())
        print(f"truth: wheel radius {truth['wheel_radius_m']:.5f} m, mount yaw {args.yaw_error_deg:.2f} deg; "
              f"config {r0:g} m, 0 deg; calibrated {est['odometry']['wheel_radius_m']:.5f} m, "
              f"{math.degrees(est['lidar']['mount_yaw_rad']):.2f} deg")
        right = _config(base, d / "right.yaml", sim=sim, calibration={"file": str(cal)})
        # dead reckoning: no scan matching, and no health stop for the lack of it
        no_sm = {"scan_matching": False, "scan_match_timeout_s": 3600.0, "max_position_std_m": 1000.0,
                 "max_yaw_std_rad": 10.0}
        variants = {
            "without the file": wrong, "with the file": right,
            "odometry only, without": _config(base, d / "w2.yaml", sim=sim, localization=no_sm),
            "odometry only, with": _config(base, d / "r2.yaml", sim=sim, localization=no_sm,
                                           calibration={"file": str(cal)}),
        }
        print(f"{args.scenario}, seeds 1..{args.seeds}: medians")
        print(f"  {'':26s} {'loc RMSE m':>11s} {'yaw RMSE deg':>13s} {'end error m':>12s} {'time s':>8s} reached")
        for name, cfg in variants.items():
            rows = [_run(cfg, args.scenario, s, d / "m.json") for s in range(1, args.seeds + 1)]
            med = {k: statistics.median(float(r.get(k) or 0.0) for r in rows) for k in KEYS[:4]}
            reached = sum(bool(r.get("reached")) for r in rows)
            print(f"  {name:26s} {med['loc_rmse_m']:11.4f} {math.degrees(med['loc_yaw_rmse_rad']):13.3f} "
                  f"{med['end_error_m']:12.4f} {med['time_s']:8.1f} {reached}/{len(rows)}")
    return 0


if __name__ == "__main__":
    sys.exit(main_())
