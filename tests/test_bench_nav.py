"""``robotnav bench nav``'s comparison with astar (issue 15): a run that reached the goal after a
collision has not arrived, so a scenario where astar only gets there by driving through people is
not one where "both modes arrive"."""

from robotnav.bench.nav import summarise, targets


def _run(sc, mode, seed, reached=True, collisions=0, tp=4, length=10.0):
    return {"scenario": sc, "mode": mode, "seed": seed, "reached": reached, "collisions": collisions,
            "turning_points": tp, "total_turn_rad": tp * 0.5, "max_curvature_inv_m": 1.0, "path_length_m": length,
            "time_s": 20.0, "min_clearance_m": 0.1, "end_error_m": 0.04, "cycle_ms_p50": 1.0, "cycle_ms_p99": 2.0,
            "overruns": 0}


def _runs():
    return ([_run("lab_static", "astar", s, tp=8, length=11.0) for s in range(2)]
            + [_run("lab_static", "hybrid", s, tp=4, length=10.9) for s in range(2)]
            # astar drives straight through the walker to the goal: 0 turning points, a collision
            + [_run("corridor_crossing", "astar", s, collisions=1, tp=0, length=9.9) for s in range(2)]
            + [_run("corridor_crossing", "hybrid", s, tp=1, length=10.0) for s in range(2)])


def test_a_colliding_run_reached_but_did_not_arrive():
    t = summarise(_runs())
    assert t["corridor_crossing/astar"]["reached"] == 1.0
    assert t["corridor_crossing/astar"]["arrived"] == 0.0
    assert t["lab_static/astar"]["arrived"] == 1.0


def test_the_comparison_leaves_out_scenarios_where_astar_arrives_only_by_colliding(capsys):
    checks = targets(summarise(_runs()))
    assert checks["all scenarios both arrive: hybrid turning points 4.0 <= 50% of astar 8.0"]
    assert checks["all scenarios both arrive: hybrid length 10.90 m <= astar 11.00 m"]
    assert not any(k.startswith("corridor_crossing: hybrid turning points") for k in checks)
    out = capsys.readouterr().out
    # the old comparison (colliding runs counted) is still printed, for the reader to judge
    assert "counting runs that collided" in out and "hybrid 5.0, astar 8.0" in out


def test_a_partly_colliding_mode_is_averaged_over_its_clean_runs_only():
    runs = [_run("lab_static", "astar", 0, tp=8), _run("lab_static", "astar", 1, collisions=2, tp=2),
            _run("lab_static", "hybrid", 0, tp=3), _run("lab_static", "hybrid", 1, tp=3)]
    t = summarise(runs)
    assert t["lab_static/astar"]["turning_points"] == 5.0         # over the runs that reached
    assert t["lab_static/astar"]["turning_points_arrived"] == 8.0  # over the runs that arrived
    assert targets(t)["lab_static: hybrid turning points <= 50% of astar"]
