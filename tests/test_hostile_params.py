"""Hostile parameters: values with no plausible bound, and products that would exhaust memory or
time at run time, are config errors naming the key and the allowed range (exit 2, one line)."""

from __future__ import annotations

import copy

import pytest
import yaml
from hostile_common import LAB_MAP, LAB_SCENARIO, SIM_YAML, refused

from robotnav.config import load_config

PLAN = ("--start", "1", "1", "--goal", "7", "9")
pytestmark = pytest.mark.timeout(60)


@pytest.fixture(scope="module")
def base() -> dict:
    return yaml.safe_load(SIM_YAML.read_text())


def config(tmp_path, base, **sections) -> str:
    data = copy.deepcopy(base)
    for section, values in sections.items():
        target = data
        *path, last = section.split("__")
        for part in [*path, last]:
            target = target.setdefault(part, {})
        target.update(values)
    p = tmp_path / "hostile.yaml"
    p.write_text(yaml.safe_dump(data))
    return str(p)


CASES = {
    # the cases
    "dwa window 50 x 40 x 25 over 400 steps": (
        {"dwa": {"samples_vx": 50, "samples_vy": 40, "samples_wz": 25, "sim_time_s": 10.0, "sim_dt_s": 0.025}},
        "dwa.samples_vx: expected candidates x steps <= 100000 rollout points a cycle",
        "50 x 40 x 25 x 400 steps = 20000000"),
    "a 100 km local layer": (
        {"perception": {"local_size_m": 100_000.0}},
        "perception.local_size_m: expected a number >= 0.5 and <= 50, got 100000", ""),
    "a scan-match search step of 1 um": (
        {"localization__scan_match": {"search_step_m": 1e-6}},
        "localization.scan_match.search_step_m: expected a number >= 0.005 and <= 1, got 1e-06", ""),
    "a path spacing of 1 nm": (
        {"planner": {"path_spacing_m": 1e-9}},
        "planner.path_spacing_m: expected a number >= 0.005 and <= 1, got 1e-09", ""),
    "l_min = l_max = 1 nm": (
        {"planner": {"l_min_m": 1e-9, "l_max_m": 1e-9}},
        "planner.l_min_m: expected a number >= 0.01 and <= 5, got 1e-09", ""),
    "10^30 encoder counts per revolution": (
        {"geometry": {"encoder_counts_per_rev": 10**30}},
        "geometry.encoder_counts_per_rev: expected a whole number >= 1 and <= 1048576, got 1e+30", ""),
    "a loop rate of 1e-300 Hz": (
        {"loop": {"rate_hz": 1e-300}},
        "loop.rate_hz: expected a number >= 1 and <= 200, got 1e-300", ""),
    # products of fields that are each in range
    "a 50 m local layer at 1 cm": (
        {"perception": {"local_size_m": 50.0, "local_resolution_m": 0.01}},
        "perception.local_resolution_m: expected a number >= local_size_m / 1000 (0.05)",
        "a layer of 5000 x 5000 cells, 200 MB an array"),
    "an exhaustive search of 5 m at 5 mm": (
        {"localization__scan_match": {"search_xy_m": 5.0, "search_step_m": 0.005}},
        "localization.scan_match.search_step_m: expected a coarse search of at most 2000000 lookups",
        "3123120780 lookups"),
    "a DWA clearance window of 100 m at 5 mm": (
        {"limits": {"max_vx_mps": 5.0, "max_wheel_speed_radps": 150.0},
         "dwa": {"sim_time_s": 10.0, "local_resolution_m": 0.005}},
        "dwa.local_resolution_m: expected a clearance window of at most 250000 cells a cycle", "cells"),
    # more of the same kinds
    "a million simulated beams": (
        {"drivers__lidar": {"beams": 1_000_000}},
        "drivers.lidar.beams: expected a whole number >= 8 and <= 8192, got 1000000", ""),
    "a 1e9 m/s robot": (
        {"limits": {"max_vx_mps": 1e9}}, "limits.max_vx_mps: expected a number > 0 and <= 5, got 1000000000.0", ""),
    "a year of scan matcher timeout": (
        {"localization": {"scan_match_timeout_s": 3e7}},
        "localization.scan_match_timeout_s: expected a number > 0 and <= 3600, got 30000000.0", ""),
    "a 100 kHz physics step": (
        {"sim": {"physics_rate_hz": 1e5}}, "sim.physics_rate_hz: expected a number >= 100 and <= 2000", ""),
}


@pytest.mark.parametrize("case", list(CASES))
def test_check_config_refuses_with_the_key_and_the_range(capsys, tmp_path, base, case):
    sections, expected, cost = CASES[case]
    p = config(tmp_path, base, **sections)
    line = refused(capsys, "check-config", p)
    assert line.startswith(f"robotnav: {p}: "), line
    assert expected in line, line
    assert cost in line, line


@pytest.mark.parametrize("case", ["a path spacing of 1 nm", "l_min = l_max = 1 nm", "a 100 km local layer"])
def test_plan_refuses_the_config_before_planning(capsys, tmp_path, base, case):
    sections, expected, _ = CASES[case]
    line = refused(capsys, "plan", LAB_MAP, *PLAN, "--config", config(tmp_path, base, **sections))
    assert expected in line


@pytest.mark.parametrize("case", ["dwa window 50 x 40 x 25 over 400 steps", "a loop rate of 1e-300 Hz",
                                  "10^30 encoder counts per revolution", "a DWA clearance window of 100 m at 5 mm"])
def test_sim_refuses_the_config_before_simulating(capsys, tmp_path, base, case):
    sections, expected, _ = CASES[case]
    line = refused(capsys, "sim", LAB_SCENARIO, "--config", config(tmp_path, base, **sections))
    assert expected in line


def test_slow_but_sane_values_are_accepted(tmp_path, base):
    """The bounds leave room: a 1 Hz loop, a 50 m layer at 5 cm, a 4096-line encoder on 64:1."""
    cfg = load_config(config(tmp_path, base, loop={"rate_hz": 1.0},
                             perception={"local_size_m": 50.0, "local_resolution_m": 0.05},
                             geometry={"encoder_counts_per_rev": 1 << 20},
                             dwa={"samples_vx": 15, "samples_vy": 11, "samples_wz": 13}))
    assert cfg.loop.rate_hz == 1.0 and cfg.geometry.encoder_counts_per_rev == 1 << 20


@pytest.mark.parametrize("name", ["robot.yaml", "sim.yaml"])
def test_the_bundled_configs_are_within_every_bound(repo_root, name):
    load_config(repo_root / "config" / name)


@pytest.mark.parametrize("key", ["drive", "geometry.wheel_radius_m", "drivers.lidar.backend", "dwa.samples_vx"])
def test_an_integer_past_float_and_text_is_a_config_error(base, key):
    """Not from a YAML file (the parser refuses 4300+ digits), but through the loading API."""
    from robotnav.config import RobotConfig
    from robotnav.core.configschema import Context, load_section
    from robotnav.core.errors import ConfigError

    data = copy.deepcopy(base)
    *path, last = key.split(".")
    target = data
    for part in path:
        target = target[part]
    target[last] = 10**5000
    with pytest.raises(ConfigError, match=f"{key}: expected .*, got a whole number of about 5000 digits"):
        load_section(RobotConfig, data, Context("x.yaml"))


@pytest.mark.parametrize("argv, expected", [
    (("plan", LAB_MAP, *PLAN, "--repeat", "1000000000"), "--repeat: expected a whole number from 1 to 1000"),
    (("plan", LAB_MAP, *PLAN, "--inflate", "1e300"), "--inflate: expected a radius from 0 to 10 m, got 1e+300"),
    (("plan", LAB_MAP, "--start", "nan", "nan", "--goal", "7", "9"), "start (nan, nan) is outside the map"),
    (("sim", LAB_SCENARIO, "--config", SIM_YAML, "--seed", str(10**30)), "--seed: expected a whole number from 0 to"),
])
def test_command_line_numbers_are_bounded(capsys, argv, expected):
    line = refused(capsys, *argv, before_work=True)
    assert expected in line, line
