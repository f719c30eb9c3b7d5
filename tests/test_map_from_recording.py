"""``robotnav map --from FILE.mcap``: a map built offline from a recording's scans, wheel states and
IMU samples, on the recorded clock; a recording with nothing to map is one line and no file."""

from __future__ import annotations

import dataclasses
import pathlib

import pytest

pytest.importorskip("mcap")

ROOT = pathlib.Path(__file__).resolve().parents[1]
SIM_S = 8.0  # the robot drives ~3 m of lab_static's room


def _record(out: pathlib.Path, wrap_lidar=None) -> None:
    from robotnav.config import load_config
    from robotnav.runtime.sim_harness import Mission
    from robotnav.sim.scenario import load_scenario
    from robotnav.telemetry.options import TelemetryOptions
    from robotnav.telemetry.simrun import sim_telemetry

    cfg = load_config(ROOT / "config" / "sim.yaml")
    sc = load_scenario(ROOT / "config" / "scenarios" / "lab_static.yaml", cfg.geometry.footprint_radius_m,
                       unknown_is_occupied=cfg.map.unknown_is_occupied)
    sc = dataclasses.replace(sc, time_limit_s=SIM_S)
    m = Mission(cfg, sc)
    factory, tel = sim_telemetry(TelemetryOptions(record=out, lossless=True), m, sc, "hybrid")
    if wrap_lidar is not None:
        inner = factory

        def factory(ctx):  # noqa: F811
            return inner(dataclasses.replace(ctx, lidar=wrap_lidar(ctx.lidar)))
    try:
        m.run(factory, mode="hybrid")
    finally:
        tel.close()


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    out = tmp_path_factory.mktemp("rec") / "drive.mcap"
    _record(out)
    return out


def test_a_map_built_from_a_recording_agrees_with_the_world(recording, tmp_path, capsys):
    import json

    from robotnav.cli import main
    from robotnav.mapping.metrics import compare_maps
    from robotnav.maps.io import load_map

    out = tmp_path / "built"
    assert main(["map", "--from", str(recording), "--out", str(out), "--json", str(tmp_path / "m.json")]) == 0
    report = json.loads((tmp_path / "m.json").read_text())
    assert report["complete"] and report["keyframes"] >= 5
    built = load_map(tmp_path / "built.yaml")  # a map_server map that the planner and the sim load
    figures = compare_maps(built, load_map(ROOT / "config" / "maps" / "lab.yaml"))
    assert figures["known_cells"] > 5000
    assert figures["agreement"] >= 0.95
    assert "mapped:" in capsys.readouterr().out


class _SilentLidar:
    """The lidar delivers nothing: a recording of a run whose lidar was unplugged."""

    def __init__(self, inner):
        self._inner = inner

    def latest_scan(self):
        return None

    def __getattr__(self, name):
        return getattr(self._inner, name)


def test_a_recording_without_scans_is_one_line_and_writes_no_map(tmp_path, capsys):
    from robotnav.cli import main

    rec = tmp_path / "no_scans.mcap"
    _record(rec, wrap_lidar=_SilentLidar)
    capsys.readouterr()
    assert main(["map", "--from", str(rec), "--out", str(tmp_path / "m")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no lidar data" in err[0]
    assert not list(tmp_path.glob("m*.yaml")) and not list(tmp_path.glob("m*.pgm"))


@pytest.mark.parametrize("extra, needle", [
    (["--from", "/nonexistent/run.mcap"], "no such recording"),
    (["--from", "/nonexistent/run.mcap", "--mission", "lab_map_loop"], "--from"),
])
def test_bad_from_arguments_are_one_line_and_exit_2(extra, needle, tmp_path, capsys):
    from robotnav.cli import main

    assert main(["map", "--out", str(tmp_path / "m"), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err
