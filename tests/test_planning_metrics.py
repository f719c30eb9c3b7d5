"""Path metrics on known polylines, and on a noisy driven trajectory."""

import math

import numpy as np
import pytest

from robotnav.maps.grid import OccupancyGrid
from robotnav.planning.metrics import (
    douglas_peucker,
    max_curvature,
    min_clearance,
    path_length,
    path_metrics,
    total_turn_rad,
    trajectory_metrics,
    turning_points,
)


def test_length_turns_and_total_turn_of_a_staircase():
    stairs = np.array([[0, 0], [1, 0], [1, 1], [2, 1], [2, 2], [2, 3]], float)
    assert path_length(stairs) == pytest.approx(5.0)
    assert turning_points(stairs) == 3  # the last vertex is collinear
    assert total_turn_rad(stairs) == pytest.approx(3 * math.pi / 2)
    gentle = np.array([[0, 0], [1, 0], [2, 0.05]], float)  # a 2.9 degree change
    assert turning_points(gentle) == 0
    assert turning_points(gentle, threshold_rad=math.radians(1)) == 1


def test_merging_counts_a_rounded_corner_once():
    t = np.linspace(0, math.pi / 2, 12)
    arc = np.stack([1 + 0.3 * np.sin(t), 0.3 - 0.3 * np.cos(t)], axis=-1)  # radius 0.3
    path = np.vstack([[[0, 0]], arc, [[1.3, 2.0]]])
    assert turning_points(path) == 0  # every vertex turns only ~8 degrees
    assert turning_points(path, merge_within_m=0.5) == 1
    zigzag = np.array([[0, 0], [0.1, 0.1], [0.2, 0], [0.3, 0.1], [0.4, 0]], float)
    assert turning_points(zigzag, merge_within_m=0.5) == 3  # alternating turns stay apart


def test_curvature_of_an_arc_and_of_a_corner():
    t = np.linspace(0, math.pi, 400)
    circle = np.stack([2 * np.cos(t), 2 * np.sin(t)], axis=-1)
    assert max_curvature(circle) == pytest.approx(0.5, rel=0.02)
    corner = np.array([[0, 0], [1, 0], [1, 1]], float)
    assert max_curvature(corner) > 10  # about (pi / 2) / 0.05 m
    assert max_curvature(np.array([[0, 0], [3, 0]], float)) == 0.0


def test_min_clearance_samples_between_vertices():
    occ = np.zeros((40, 40), bool)
    occ[20, 20] = True  # a post at (1.025, 1.025)
    grid = OccupancyGrid(occ, 0.05)
    line = np.array([[0.2, 1.025], [1.8, 1.025]])  # passes over the post, vertices far away
    assert min_clearance(line, grid.distance) == pytest.approx(0.0, abs=1e-6)
    beside = line + [0.0, 0.3]
    assert min_clearance(beside, grid.distance) == pytest.approx(0.3, abs=0.02)


def test_douglas_peucker_keeps_the_corner_of_a_noisy_l():
    rng = np.random.default_rng(0)
    s = np.linspace(0, 2, 200)
    clean = np.where(s[:, None] < 1, np.stack([s, 0 * s], -1), np.stack([0 * s + 1, s - 1], -1))
    noisy = clean + rng.normal(0, 0.004, clean.shape)
    simple = douglas_peucker(noisy, 0.03)
    assert len(simple) == 3
    assert simple[1] == pytest.approx([1.0, 0.0], abs=0.03)


def test_trajectory_metrics_on_a_noisy_driven_l():
    rng = np.random.default_rng(1)
    # a driven L: straight 2 m, a 90 degree turn of radius 0.4 m, straight 2 m, sampled at 1 cm
    a = np.stack([np.linspace(0, 2, 200), np.zeros(200)], -1)
    t = np.linspace(-math.pi / 2, 0, 63)
    arc = np.stack([2 + 0.4 * np.cos(t), 0.4 + 0.4 * np.sin(t)], -1)
    b = np.stack([np.full(200, 2.4), np.linspace(0.4, 2.4, 200)], -1)
    xy = np.vstack([a, arc, b]) + rng.normal(0, 0.003, (463, 2))
    m = trajectory_metrics(xy)
    true_len = 4 + math.pi * 0.4 / 2
    assert m.length_m == pytest.approx(true_len, rel=0.02)
    assert m.turning_points == 1
    assert m.total_turn_rad == pytest.approx(math.pi / 2, abs=0.1)
    assert 1.5 < m.max_curvature_inv_m < 5.0  # about 1 / 0.4 m
    assert math.isnan(m.min_clearance_m)


def test_path_metrics_has_the_json_keys():
    pts = np.array([[0, 0], [1, 0], [1, 1]], float)
    m = path_metrics(pts, pts, None, path_nodes=3, expanded_nodes=10, plan_time_ms=1.5).as_dict()
    assert set(m) == {"length_m", "turning_points", "total_turn_rad", "max_curvature_inv_m",
                      "min_clearance_m", "path_nodes", "expanded_nodes", "plan_time_ms"}
    assert m["turning_points"] == 1 and m["path_nodes"] == 3
