"""Fuzz: malformed maps, configs, scenarios and missions thrown at the loaders end in a typed
error (robotnav.core.errors) or a valid object, never another exception.

Derandomized and without an example database, so every run tries the same examples; the
counts keep the whole file to seconds. Each example must finish within a deadline 100s of times
what a load takes (milliseconds), so a loader that reads a hostile file for minutes fails here.
"""

from __future__ import annotations

import copy
import datetime
import math
import pathlib
import re

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from robotnav.config import RobotConfig, load_config
from robotnav.core.configschema import Context, load_section
from robotnav.core.errors import RobotnavError
from robotnav.maps.io import load_map, read_pgm
from robotnav.runtime.mission_file import load_mission
from robotnav.sim.scenario import load_scenario

ROOT = pathlib.Path(__file__).resolve().parents[1]
SIM_YAML = ROOT / "config" / "sim.yaml"
SCENARIO = ROOT / "config" / "scenarios" / "lab_dynamic.yaml"
MISSION = ROOT / "config" / "missions" / "lab_patrol.yaml"
LAB_MAP = ROOT / "config" / "maps" / "lab.yaml"

FUZZ = settings(max_examples=40, derandomize=True, database=None, deadline=datetime.timedelta(seconds=10),
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
pytestmark = pytest.mark.timeout(300)

# YAML values an attacker might put anywhere: extremes, wrong types, nesting
scalars = st.one_of(
    st.none(), st.booleans(),
    st.integers(min_value=-(10**40), max_value=10**40),
    st.sampled_from([0, -1, 1, 2**31, 2**63, 10**30, 10**300]),
    st.just(5000).map(lambda digits: 10**digits),  # past Python's int-to-text limit
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([1e-300, 1e-9, 1e-6, 1e300, -0.0, math.pi, 1e9]),
    st.text(max_size=20), st.sampled_from(["", "/dev/zero", "../" * 50, "\x00", "mecanum", "sim"]),
)
values = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=8), inner, max_size=4)), max_leaves=12)


def _paths(data, prefix=()):
    """Every dotted path of a nested mapping (the keys an attacker can set)."""
    out = []
    if isinstance(data, dict):
        for k, v in data.items():
            out.append((*prefix, k))
            out.extend(_paths(v, (*prefix, k)))
    return out


def _set(data, path, value):
    target = data
    for k in path[:-1]:
        target = target[k]
    target[path[-1]] = value


NUMBER = re.compile(r"(?<![\w.])-?\d+(\.\d+)?")


def _mutate_text(text: str, edits, swaps=()) -> str:
    """Replace the k-th number of the text by a hostile scalar, then cut and insert at random."""
    for k, scalar in swaps:
        found = list(NUMBER.finditer(text))
        if found:
            m = found[k % len(found)]
            text = text[:m.start()] + scalar + text[m.end():]
    for pos, cut, insert in edits:
        i = pos % (len(text) + 1)
        text = text[:i] + insert + text[i + cut:]
    return text


NASTY = ["9" * 5000, "[" * 3000, "{a: " * 100, "&a [*a]", "*undefined", "!!python/object:os.system",
         "!!binary AAAA", "? [a, b]\n: 1", "\n---\n", "\x00", "\ufeff", ": : :", "<<: *a", "1e999", ".nan"]
text_edits = st.lists(st.tuples(st.integers(0, 10_000), st.integers(0, 30),
                                st.one_of(st.text(alphabet="[]{}:,-&*!|>'\"#\n \t?%@`01e.+", max_size=12),
                                          st.sampled_from(NASTY))),
                      min_size=0, max_size=6)
number_swaps = st.lists(st.tuples(st.integers(0, 100), st.sampled_from(
    ["9" * 5000, "-" + "9" * 5000, "1e999", ".nan", "-.inf", "0x" + "f" * 40, "0o777", "1_000_000",
     "[" * 50 + "]" * 50, "&a [*a]", "!!float 1e400", "2001-12-14", "~", "''", "yes"])), max_size=3)

OUTCOMES: list = []
SIM_DATA = yaml.safe_load(SIM_YAML.read_text())
SIM_KEYS = _paths(SIM_DATA) + [("dwa", "samples_vx"), ("perception", "local_size_m"),
                               ("localization", "scan_match"), ("planner", "path_spacing_m"), ("bogus",)]
SCENARIO_DATA = yaml.safe_load(SCENARIO.read_text())
SCENARIO_KEYS = _paths(SCENARIO_DATA) + [("static_additions",), ("goal",), ("seed",)]


def _dump(data) -> str | None:
    """YAML text of ``data``; None for what PyYAML cannot write (integers past 4300 digits)."""
    try:
        return yaml.safe_dump(data)
    except ValueError:
        return None


def typed_or_valid(load, *args):
    """Call a loader: a RobotnavError or a result; anything else fails the test."""
    try:
        return load(*args)
    except RobotnavError as e:
        assert "\n" not in str(e)
        return None


@FUZZ
@given(key=st.sampled_from(SIM_KEYS), value=values)
def test_config_with_a_hostile_value_anywhere(tmp_path, key, value):
    data = copy.deepcopy(SIM_DATA)
    if key[0] not in data:
        data[key[0]] = {}
    try:
        _set(data, key, value)
    except (TypeError, KeyError):
        return
    typed_or_valid(load_section, RobotConfig, data, Context("fuzz.yaml"))
    text = _dump(data)
    if text is not None:
        p = tmp_path / "c.yaml"
        p.write_text(text)
        typed_or_valid(load_config, p)


@FUZZ
@given(edits=text_edits, swaps=number_swaps)
def test_config_text_mangled(tmp_path, edits, swaps):
    p = tmp_path / "c.yaml"
    p.write_text(_mutate_text(SIM_YAML.read_text(), edits, swaps))
    typed_or_valid(load_config, p)


@FUZZ
@given(key=st.sampled_from(SCENARIO_KEYS), value=values)
def test_scenario_with_a_hostile_value_anywhere(tmp_path, key, value):
    data = copy.deepcopy(SCENARIO_DATA)
    data["map"] = str(LAB_MAP)
    try:
        _set(data, key, value)
    except (TypeError, KeyError, IndexError):
        return
    text = _dump(data)
    if text is not None:
        p = tmp_path / "s.yaml"
        p.write_text(text)
        typed_or_valid(load_scenario, p, 0.18)


@FUZZ
@given(edits=text_edits, swaps=number_swaps)
def test_scenario_and_mission_text_mangled(tmp_path, edits, swaps):
    for src, load in ((SCENARIO, lambda p: load_scenario(p, 0.18)), (MISSION, load_mission)):
        p = tmp_path / src.name
        p.write_text(_mutate_text(src.read_text().replace("../maps/lab.yaml", str(LAB_MAP)), edits, swaps))
        typed_or_valid(load, p)


@FUZZ
@given(waypoints=values, initial=values, loop=values)
def test_mission_with_hostile_fields(tmp_path, waypoints, initial, loop):
    text = _dump({"map": str(LAB_MAP), "waypoints": waypoints, "initial_pose": initial, "loop": loop})
    if text is not None:
        p = tmp_path / "m.yaml"
        p.write_text(text)
        typed_or_valid(load_mission, p)


# mostly images that pass the header checks, so the pixel checks are reached too
dims = st.sampled_from([1, 2, 3, 7, 16, 40, 0, 2048, 4096, 8000, 10**9, 10**12])


@settings(FUZZ, max_examples=80)
@given(kind=st.sampled_from([b"P5", b"P5", b"P2", b"P2", b"P6", b"P"]), w=dims, h=dims,
       maxval=st.sampled_from([1, 100, 200, 254, 255, 256, 1000, 65535, 0, 65536, 10**20]),
       comment=st.sampled_from([b"", b"", b"# c\n", b"#" * 5000 + b"\n"]),
       size=st.sampled_from(["exact", "exact", "exact", "short", "long"]), data=st.data())
def test_pgm_images_fuzzed(tmp_path, kind, w, h, maxval, comment, size, data):
    header = kind + b"\n" + comment + b"%d %d\n%d\n" % (w, h, maxval)
    n = min(w * h, 2000) * (2 if kind == b"P2" or maxval > 255 else 1)  # pixel bytes promised (small images)
    n = {"exact": n, "short": max(0, n - 1), "long": n + 10}[size]
    if kind == b"P2":
        pixels = data.draw(st.lists(st.one_of(st.integers(0, 300), st.integers(-5, 10**6)), min_size=n // 2,
                                    max_size=n // 2 + 1))
        body = b" ".join(b"%d" % v for v in pixels)
    else:
        body = data.draw(st.binary(min_size=n, max_size=n))
    p = tmp_path / "m.pgm"
    p.write_bytes(header + body)
    img = typed_or_valid(read_pgm, p)
    OUTCOMES.append("ok" if img is not None else "refused")
    if img is not None:
        assert img.shape == (h, w) and img.min() >= 0 and img.max() <= 255.0 + 1e-9


@FUZZ
@given(key=st.sampled_from(["image", "resolution", "origin", "occupied_thresh", "free_thresh",
                            "negate", "mode", "extra"]), value=values)
def test_map_yaml_with_a_hostile_value_anywhere(tmp_path, key, value):
    (tmp_path / "m.pgm").write_bytes(b"P5\n6 4\n255\n" + bytes([254, 0, 205] * 8))
    data = {"image": "m.pgm", "resolution": 0.05, "origin": [0.0, 0.0, 0.0], "negate": 0,
            "occupied_thresh": 0.65, "free_thresh": 0.196, key: value}
    text = _dump(data)
    if text is not None:
        p = tmp_path / "m.yaml"
        p.write_text(text)
        grid = typed_or_valid(load_map, p)
        if grid is not None:
            assert grid.shape == (4, 6)
