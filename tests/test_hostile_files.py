"""Hostile files: configs, scenarios, missions and maps that are devices, FIFOs, huge, deeply
nested or lying about their size are refused in one line (exit 2) before they are read."""

from __future__ import annotations

import os
import pathlib

import pytest
from hostile_common import LAB_SCENARIO, SIM_YAML, memory_peak_below, refused

from robotnav.core.configschema import MAX_YAML_BYTES, MAX_YAML_DEPTH, read_yaml
from robotnav.core.errors import ConfigError, MapError
from robotnav.maps.io import MAX_MAP_CELLS, load_map
from robotnav.runtime.mission_file import load_mission
from robotnav.sim.scenario import load_scenario

MAP_YAML = "image: {image}\nresolution: 0.05\norigin: [0.0, 0.0, 0.0]\n"
PLAN = ("--start", "0.5", "0.5", "--goal", "1.5", "1.5")
pytestmark = pytest.mark.timeout(60)  # a reader that blocks on a FIFO fails here, not forever


@pytest.fixture
def fifo(tmp_path) -> pathlib.Path:
    p = tmp_path / "fifo.yaml"
    os.mkfifo(p)
    return p


def map_with_image(tmp_path, image: str | pathlib.Path, pgm: bytes | None = None) -> pathlib.Path:
    if pgm is not None:
        (tmp_path / str(image)).write_bytes(pgm)
    y = tmp_path / "m.yaml"
    y.write_text(MAP_YAML.format(image=image))
    return y


# configs ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("special", ["fifo", "/dev/zero", "folder"])
def test_a_config_that_is_not_a_regular_file_is_refused_before_open(capsys, tmp_path, fifo, special):
    path = {"fifo": fifo, "folder": tmp_path}.get(special, special)
    line = refused(capsys, "check-config", path)
    kind = {"fifo": "a FIFO", "/dev/zero": "a character device", "folder": "a directory"}[special]
    assert f"{path}: expected a regular file of at most 256 KiB, got {kind}" in line


def test_an_oversized_config_says_the_limit(capsys, tmp_path):
    p = tmp_path / "big.yaml"
    p.write_text("# padding\n" * (MAX_YAML_BYTES // 10 + 1))
    line = refused(capsys, "check-config", p)
    assert "expected a regular file of at most 256 KiB, got 256 KiB" in line


@pytest.mark.parametrize("text, problem", [
    ("a: " + "[" * 5000 + "]" * 5000 + "\n", "nesting"),
    ("a: " + "{b: " * 200 + "1" + "}" * 200 + "\n", "nesting"),
    ("drive: mecanum\ndrive: differential\n", "a duplicate key 'drive' at line 2"),
    ("a: 1\n---\nb: 2\n", "expected a single document in the stream but found another document"),
    ("a: &a [*a]\n", "a recursive alias *a"),
    ("x: " + "9" * 5000 + "\n", "a value that cannot be converted"),
    ("".join(f"l{i}: &l{i} [{', '.join([f'*l{i - 1}'] * 9)}]\n" if i else "l0: &l0 [x, x, x, x, x, x, x, x, x]\n"
             for i in range(7)), "more than 50000 nodes"),
])
def test_hostile_yaml_is_one_line(capsys, tmp_path, text, problem):
    p = tmp_path / "c.yaml"
    p.write_text(text)
    line = refused(capsys, "check-config", p)
    assert f"{p}: expected valid YAML, got " in line and problem in line, line


def test_the_depth_limit_still_allows_real_nesting(tmp_path):
    p = tmp_path / "ok.yaml"
    p.write_text("a: " + "[" * (MAX_YAML_DEPTH - 1) + "]" * (MAX_YAML_DEPTH - 1) + "\n")
    assert read_yaml(p)["a"] is not None


# scenarios and missions --------------------------------------------------------------------------
def test_a_scenario_that_is_a_fifo_is_refused_through_the_cli(capsys, fifo):
    line = refused(capsys, "sim", fifo, "--config", SIM_YAML)
    assert "got a FIFO" in line


def test_a_scenario_naming_a_device_as_its_map(tmp_path):
    p = tmp_path / "s.yaml"
    p.write_text(LAB_SCENARIO.read_text().replace("../maps/lab.yaml", "/dev/zero"))
    with pytest.raises(ConfigError, match=r"map: expected a valid map_server map, got /dev/zero: "
                                          r"expected a regular map file of at most 64 KiB, got a character device"):
        load_scenario(p, 0.18)


def test_a_mission_that_is_a_device_or_too_deep(tmp_path, fifo):
    with pytest.raises(ConfigError, match="got a character device"):
        load_mission("/dev/zero")
    with pytest.raises(ConfigError, match="got a FIFO"):
        load_mission(fifo)
    deep = tmp_path / "m.yaml"
    deep.write_text("map: x.yaml\nwaypoints: " + "[" * 100 + "]" * 100 + "\n")
    with pytest.raises(ConfigError, match="nesting deeper than"):
        load_mission(deep)


def test_a_mission_with_too_many_waypoints_is_refused_before_conversion(tmp_path):
    p = tmp_path / "m.yaml"
    p.write_text("map: x.yaml\nwaypoints: [" + ", ".join(["[1, 2]"] * 10_001) + "]\n")
    with pytest.raises(ConfigError, match=r"waypoints: expected a list of at most 10000 items, got a list of 10001"):
        load_mission(p)


# maps ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("special", ["/dev/zero", "/dev/urandom", "fifo"])
def test_a_map_image_that_is_a_device_or_fifo_is_refused_before_open(capsys, tmp_path, special):
    image = tmp_path / "img.pgm" if special == "fifo" else pathlib.Path(special)
    if special == "fifo":
        os.mkfifo(image)
    line = refused(capsys, "plan", map_with_image(tmp_path, image), *PLAN)
    assert f"{image}: image: expected a regular image file of at most" in line


def test_a_map_yaml_that_is_a_device(capsys):
    line = refused(capsys, "plan", "/dev/zero", *PLAN)
    assert "/dev/zero: expected a regular map file of at most 64 KiB, got a character device" in line


@pytest.mark.parametrize("header", [b"P5\n8000 8000\n255\n", b"P2\n8000 8000\n255\n",
                                    b"P5\n999999999 999999999\n255\n"])
def test_a_huge_pgm_header_is_refused_from_the_header_alone(capsys, tmp_path, header):
    y = map_with_image(tmp_path, "m.pgm", header + bytes(1000))
    line = refused(capsys, "plan", y, *PLAN)
    assert f"at most {MAX_MAP_CELLS} cells (2048 x 2048) are allowed" in line and "MB to plan on" in line
    with memory_peak_below(1_000_000), pytest.raises(MapError):  # the loader alone: no import noise
        load_map(y)


@pytest.mark.parametrize("header, problem", [
    (b"P5\n2000 2000\n255\n", "truncated PGM: 1000 of 4000000 pixel bytes"),
    (b"P5\n2000 2000\n65535\n", "truncated PGM: 1000 of 8000000 pixel bytes"),
    (b"P2\n2000 2000\n255\n", "bytes cannot hold 4000000 ASCII pixels"),
])
def test_a_pgm_header_is_checked_against_the_file_size_before_allocating(capsys, tmp_path, header, problem):
    y = map_with_image(tmp_path, "m.pgm", header + bytes(1000))
    line = refused(capsys, "plan", y, *PLAN)
    assert problem in line
    with memory_peak_below(1_000_000), pytest.raises(MapError):
        load_map(y)


@pytest.mark.parametrize("pgm, problem", [
    (b"P2\n2 2\n255\n1 2 3 99999999999999999999999\n", "a pixel of more than 5 digits"),
    (b"P2\n2 2\n255\n1 2 3 256\n", "pixel value 256 above the header's maxval 255"),
    (b"P2\n2 2\n100\n1 2 3 -4\n", "not a whole number"),
    (b"P2\n2 2\n255\n1 2 3 0x10\n", "not a whole number"),
    (b"P5\n2 2\n100\n\x00\x01\x02\xff", "pixel value 255 above the header's maxval 100"),
    (b"P2\n2 2\n255\n1 2 3 " + b"7" * 3_000_000 + b"\n", "a pixel of more than 5 digits"),
])
def test_pgm_pixels_out_of_range_are_one_line(capsys, tmp_path, pgm, problem):
    line = refused(capsys, "plan", map_with_image(tmp_path, "m.pgm", pgm), *PLAN)
    assert "m.pgm: " in line and problem in line, line


def test_a_p2_map_within_the_limits_loads(tmp_path):
    y = map_with_image(tmp_path, "m.pgm", b"P2\n# a comment\n3 2\n255\n0 254 254\n254 254 205\n")
    grid = load_map(y)
    assert grid.shape == (2, 3) and bool(grid.occupied[1, 0]) and bool(grid.unknown[0, 2])


@pytest.mark.parametrize("yaml_text, problem", [
    ("image: m.pgm\nresolution: 0.000001\norigin: [0, 0, 0]\n", "resolution: expected a number in [0.005, 1.0]"),
    ("image: m.pgm\nresolution: 0.05\norigin: [1e300, 0, 0]\n", "origin: expected [x, y, yaw], numbers within"),
    ("image: m.pgm\nresolution: 0.05\norigin: [.nan, 0, 0]\n", "origin: expected [x, y, yaw]"),
    ("image: [" * 100 + "]" * 100 + "\n", "malformed YAML: nesting deeper than"),
    ("image: m.pgm\nimage: n.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n", "malformed YAML: a duplicate key"),
])
def test_hostile_map_yaml_is_one_line(capsys, tmp_path, yaml_text, problem):
    (tmp_path / "m.pgm").write_bytes(b"P5\n4 4\n255\n" + bytes([254]) * 16)
    y = tmp_path / "m.yaml"
    y.write_text(yaml_text)
    with pytest.raises(MapError) as ei:
        load_map(y)
    assert problem in str(ei.value) and "\n" not in str(ei.value)
    line = refused(capsys, "plan", y, *PLAN)
    assert problem in line
