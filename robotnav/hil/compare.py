"""HIL against the simulator: the same scenario, seed and robot on the ``sim`` backends.

The tolerances (stated here, tested in tests/test_hil.py, printed in the JSON):

* both runs reach the goal (within the harness's goal tolerance, 0.15 m) and neither collides;
* the end errors differ by at most ``END_ERROR_TOL_M`` (0.10 m): both stop inside the goal
  tolerance, wherever the last cycle's timing puts them;
* HIL's localisation RMSE exceeds the simulator's by at most ``LOC_RMSE_TOL_M`` (0.05 m): the
  drivers' real timestamps (revolutions timed from their byte arrival, the MCU's clock mapped to
  the host's), a quantised IMU and a loop paced on a loaded machine's clock may cost a few
  centimetres, not more.

Times are not compared: the real clock runs the stack at whatever pace the machine allows.
"""

from __future__ import annotations

END_ERROR_TOL_M = 0.10
LOC_RMSE_TOL_M = 0.05
KEYS = ("reached", "collisions", "end_error_m", "loc_rmse_m", "time_s", "path_length_m")


def agreement(hil: dict, sim: dict) -> dict:
    """The two runs' figures side by side, each check, and ``agrees`` (all of them)."""
    checks = {
        "both_reached": bool(hil.get("reached")) and bool(sim.get("reached")),
        "no_collisions": hil.get("collisions", 1) == 0 and sim.get("collisions", 1) == 0,
        "end_error_within_tol": abs(float(hil.get("end_error_m", 1e9)) - float(sim.get("end_error_m", 1e9)))
        <= END_ERROR_TOL_M,
        "loc_rmse_within_tol": ("loc_rmse_m" in hil and "loc_rmse_m" in sim
                                and float(hil["loc_rmse_m"]) <= float(sim["loc_rmse_m"]) + LOC_RMSE_TOL_M),
    }
    return {"hil": {k: hil.get(k) for k in KEYS}, "sim": {k: sim.get(k) for k in KEYS},
            "tolerances": {"end_error_m": END_ERROR_TOL_M, "loc_rmse_m": LOC_RMSE_TOL_M},
            "checks": checks, "agrees": all(checks.values())}
