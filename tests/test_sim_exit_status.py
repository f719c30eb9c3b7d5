"""``robotnav sim``'s exit status: 0 only for a run that reached the goal with no collision."""

import json
import pathlib

from robotnav.cli import build_parser, main
from robotnav.commands.sim import exit_status

ROOT = pathlib.Path(__file__).resolve().parents[1]
CFG = str(ROOT / "config" / "sim.yaml")


def _scenario(tmp_path, goal, limit_s):
    p = tmp_path / "s.yaml"
    p.write_text(f"map: {ROOT / 'config/maps/lab.yaml'}\nstart: [1.0, 1.0, 0.0]\ngoal: {goal}\n"
                 f"time_limit_s: {limit_s}\nseed: 4\n")
    return str(p)


def test_not_reached_in_the_time_limit_exits_1(tmp_path, capsys):
    out = tmp_path / "r.json"
    rc = main(["sim", _scenario(tmp_path, "[7.0, 9.0]", 0.5), "--config", CFG, "--json", str(out)])
    result = json.loads(out.read_text())  # the JSON is written for a failed run too
    assert not result["reached"]
    assert rc == 1
    assert "NOT reached" in capsys.readouterr().out


def test_reached_without_collision_exits_0(tmp_path):
    out = tmp_path / "r.json"
    rc = main(["sim", _scenario(tmp_path, "[2.0, 1.2]", 20), "--config", CFG, "--json", str(out)])
    result = json.loads(out.read_text())
    assert result["reached"] and result["collisions"] == 0
    assert rc == 0


def test_a_collision_fails_the_run_even_when_the_goal_is_reached():
    assert exit_status({"reached": True, "collisions": 0}) == 0
    assert exit_status({"reached": True, "collisions": 2}) == 1
    assert exit_status({"reached": False, "collisions": 0}) == 1


def test_help_documents_the_exit_status():
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    text = " ".join(sub.choices["sim"].format_help().split())
    assert "exit status: 0 when the goal was reached with no collision" in text
    assert "1 when the goal was not reached" in text
