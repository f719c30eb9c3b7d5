"""DWA parameters: bad values are one-line config errors; the benchmark runs and agrees with its
per-candidate baseline."""

from __future__ import annotations

import pytest

from robotnav.control.params import DWAParams
from robotnav.core.configschema import Context, load_section
from robotnav.core.errors import ConfigError


def load(data):
    return load_section(DWAParams, data, Context("config/robot.yaml"), "dwa")


@pytest.mark.parametrize("data, key, expected", [
    ({"sim_time_s": 0.5, "sim_dt_s": 0.8}, "dwa.sim_dt_s", "expected a number <= sim_time_s (0.5)"),
    ({"sim_time_s": 10.0, "sim_dt_s": 0.01}, "dwa.sim_dt_s", "expected a number >= sim_time_s / 400"),
    ({"beta_stob": -0.7}, "dwa.beta_stob", "expected a number >= 0 and <= 1000, got -0.7"),
    ({"gamma_velo": -1}, "dwa.gamma_velo", "expected a number >= 0 and <= 1000, got -1"),
    ({"samples_vx": 0}, "dwa.samples_vx", "expected a whole number >= 1 and <= 101, got 0"),
    ({"samples_wz": 0}, "dwa.samples_wz", "expected a whole number >= 1 and <= 101, got 0"),
    ({"samples_vy": 2.5}, "dwa.samples_vy", "expected a whole number >= 1 and <= 101, got 2.5"),
    ({"sigma": 0}, "dwa.sigma", "expected a number > 0 and <= 1000, got 0"),
    ({"alpha_head": 0, "beta_stob": 0, "delta_dyob": 0, "gamma_velo": 0}, "dwa.alpha_head",
     "expected at least one of alpha_head, beta_stob, delta_dyob, gamma_velo > 0"),
    ({"yaw_mode": "spin"}, "dwa.yaw_mode", "expected one of hold, face_goal, got 'spin'"),
    ({"stob_cap_m": "far"}, "dwa.stob_cap_m", "expected a number > 0 and <= 5, got 'far'"),
    ({"sim_time": 1.0}, "dwa.sim_time", "expected a known key"),
])
def test_bad_parameters_are_one_line_config_errors(data, key, expected):
    with pytest.raises(ConfigError) as ei:
        load(data)
    msg = str(ei.value)
    assert "\n" not in msg
    assert msg.startswith(f"config/robot.yaml: {key}: "), msg
    assert expected in msg, msg


def test_defaults_are_the_papers_weights():
    p = load({})
    assert (p.alpha_head, p.beta_stob, p.delta_dyob, p.gamma_velo) == (0.7, 0.7, 0.1, 0.1)
    assert p.n_steps == 20 and p.samples_vx * p.samples_vy * p.samples_wz == 567


def test_benchmark_runs_and_matches_the_per_candidate_baseline(capsys):
    from robotnav.bench import dwa

    out = dwa.run(quick=True)
    for key in ("candidates", "steps", "scan_points", "dynamic_obstacles", "cycle_ms_median",
                "baseline_ms_median", "speedup"):
        assert key in out
    assert out["candidates"] >= 2000 and out["steps"] >= 20
    assert out["scan_points"] == 720 and out["dynamic_obstacles"] == 5
    # the vectorised controller and the one-at-a-time baseline choose the same command
    assert out["chosen_twist"] == pytest.approx(out["baseline_twist"], abs=1e-9)
    assert "speedup" in capsys.readouterr().out
