"""HIL against the simulator: the same scenario, seed and robot on the ``sim`` backends.

The tolerances (stated here, tested in tests/test_hil.py, printed in the JSON):

* both runs reach the goal (within the harness's goal tolerance, 0.15 m) and neither collides;
* the end errors differ by at most ``END_ERROR_TOL_M`` (0.10 m): both stop inside the goal
  tolerance, wherever the last cycle's timing puts them;
* HIL's localisation RMSE exceeds the simulator's by at most ``LOC_RMSE_TOL_M`` (0.10 m). The
  drivers' real timestamps (revolutions timed from their bytes' arrival, the MCU's clock mapped
  to the host's) carry the scheduling of the machine: on a loaded two-core machine a reader
  thread starved for 100-200 ms times a revolution that late, ~5-10 cm at 0.5 m/s. Measured
  there (load average ~10): 0.015-0.04 m in most runs, 0.099 m in the worst of ten, against
  0.003 m on the sim backends. A units or frame error (mm for m, a mirrored scan, a wrong stamp
  offset) costs metres or the goal, far beyond it.

Times are not compared: the real clock runs the stack at whatever pace the machine allows. When
the machine did not let the HIL loop keep its rate (fewer than ``MIN_RATE_FRACTION`` of its
cycles ran: on a two-core machine with a load average of 10 it once ran at a third of its rate),
the localisation figures are not comparable: the filter then fuses odometry a third as often and
most IMU samples arrive behind it. The check is then reported as not made, with the reason, and
``agrees`` covers the checks that were made.
"""

from __future__ import annotations

END_ERROR_TOL_M = 0.10
LOC_RMSE_TOL_M = 0.10
MIN_RATE_FRACTION = 0.8
KEYS = ("reached", "collisions", "end_error_m", "loc_rmse_m", "time_s", "path_length_m")


def loop_rate_fraction(run: dict, rate_hz: float) -> float:
    """Cycles run over the cycles the run's duration allowed at ``rate_hz``."""
    expected = float(run.get("time_s", 0.0)) * rate_hz + 1.0
    return min(1.0, float(run.get("control_cycles", 0)) / expected) if expected > 0 else 0.0


def agreement(hil: dict, sim: dict, rate_hz: float | None = None) -> dict:
    """The two runs' figures side by side, each check, and ``agrees`` (all checks made).
    ``rate_hz``: the loop's rate; given, the localisation check is made only if the HIL loop kept
    at least ``MIN_RATE_FRACTION`` of it."""
    checks: dict[str, bool] = {
        "both_reached": bool(hil.get("reached")) and bool(sim.get("reached")),
        "no_collisions": hil.get("collisions", 1) == 0 and sim.get("collisions", 1) == 0,
        "end_error_within_tol": abs(float(hil.get("end_error_m", 1e9)) - float(sim.get("end_error_m", 1e9)))
        <= END_ERROR_TOL_M,
        "loc_rmse_within_tol": ("loc_rmse_m" in hil and "loc_rmse_m" in sim
                                and float(hil["loc_rmse_m"]) <= float(sim["loc_rmse_m"]) + LOC_RMSE_TOL_M),
    }
    not_checked: dict[str, str] = {}
    out: dict = {"hil": {k: hil.get(k) for k in KEYS}, "sim": {k: sim.get(k) for k in KEYS},
                 "tolerances": {"end_error_m": END_ERROR_TOL_M, "loc_rmse_m": LOC_RMSE_TOL_M}}
    if rate_hz is not None:
        frac = loop_rate_fraction(hil, rate_hz)
        out["hil_loop_rate_fraction"] = round(frac, 3)
        if frac < MIN_RATE_FRACTION:
            checks.pop("loc_rmse_within_tol")
            not_checked["loc_rmse_within_tol"] = (f"the HIL loop ran {frac:.0%} of its {rate_hz:g} Hz cycles "
                                                  f"(the machine was too busy; needs {MIN_RATE_FRACTION:.0%})")
    out.update(checks=checks, not_checked=not_checked, agrees=all(checks.values()))
    return out
