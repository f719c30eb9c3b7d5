"""score_tracks on hand-made tracks and truths."""

import math
from dataclasses import dataclass

import numpy as np
import pytest

from robotnav.perception.scoring import score_tracks


@dataclass
class T:
    id: int
    position: tuple
    velocity: tuple
    confirmed: bool = True


def _truth(k):
    return [(1.0 + 0.1 * k, 2.0, 1.0, 0.0, 0.2), (5.0, 5.0 - 0.05 * k, 0.0, -0.5, 0.3)]


def test_perfect_tracks_score_zero():
    tracks = [[T(1, _truth(k)[0][:2], (1.0, 0.0)), T(2, _truth(k)[1][:2], (0.0, -0.5))] for k in range(10)]
    fig = score_tracks(tracks, [_truth(k) for k in range(10)])
    assert fig["track_pos_rmse_m"] == pytest.approx(0.0, abs=1e-12)
    assert fig["track_vel_rmse_mps"] == pytest.approx(0.0, abs=1e-12)
    assert fig["missed_obstacle_s"] == 0.0 and fig["false_tracks"] == 0 and fig["matched_samples"] == 20


def test_errors_are_root_mean_squared_over_matches():
    tracks = []
    for k in range(10):
        a, b = _truth(k)
        tracks.append([T(1, (a[0] + 0.03, a[1] + 0.04), (1.1, 0.0)),   # 0.05 m, 0.1 m/s off
                       T(2, (b[0] - 0.1, b[1]), (0.0, -0.2))])          # 0.1 m, 0.3 m/s off
    fig = score_tracks(tracks, [_truth(k) for k in range(10)])
    assert fig["track_pos_rmse_m"] == pytest.approx(math.sqrt((0.05 ** 2 + 0.1 ** 2) / 2))
    assert fig["track_vel_rmse_mps"] == pytest.approx(math.sqrt((0.1 ** 2 + 0.3 ** 2) / 2))
    # velocity only over obstacles in the speed range: the 0.5 m/s one is left out
    fig = score_tracks(tracks, [_truth(k) for k in range(10)], speed_range_mps=(0.8, 1.2))
    assert fig["track_vel_rmse_mps"] == pytest.approx(0.1)


def test_missed_time_counts_cycles_with_an_unmatched_nearby_obstacle():
    truth = [_truth(k) for k in range(10)]
    tracks = [[T(1, truth[k][0][:2], (1.0, 0.0))] if k >= 3 else [] for k in range(10)]
    # obstacle 2 is never tracked; obstacle 1 only from cycle 3
    assert score_tracks(tracks, truth, dt_s=0.1)["missed_obstacle_s"] == pytest.approx(1.0)
    # a robot far from obstacle 2 (more than 4 m) only misses obstacle 1 in cycles 0..2
    robot = [(1.0, 2.0)] * 10
    fig = score_tracks(tracks, truth, robot_xy_per_cycle=robot, dt_s=0.1)
    assert fig["missed_obstacle_s"] == pytest.approx(0.3)


def test_tentative_tracks_do_not_count_and_far_tracks_do_not_match():
    truth = [_truth(0)]
    tracks = [[T(1, truth[0][0][:2], (1.0, 0.0), confirmed=False), T(2, (9.0, 9.0), (0.0, 0.0))]]
    fig = score_tracks(tracks, truth)
    assert fig["matched_samples"] == 0 and fig["track_pos_rmse_m"] is None
    assert fig["false_tracks"] == 1  # the confirmed one matches nothing
    assert fig["missed_obstacle_s"] == pytest.approx(0.1)


def test_false_tracks_are_ids_mostly_unmatched():
    truth = [_truth(k) for k in range(10)]
    tracks = []
    for k in range(10):
        cyc = [T(1, truth[k][0][:2], (1.0, 0.0))]
        cyc.append(T(7, (8.0, 1.0), (0.5, 0.0)))                  # a wall ghost, never matched
        if k < 4:
            cyc.append(T(9, truth[k][1][:2], (0.0, -0.5)))         # matched, then gone
        tracks.append(cyc)
    fig = score_tracks(tracks, truth)
    assert fig["false_tracks"] == 1


def test_bad_input_is_rejected():
    with pytest.raises(ValueError):
        score_tracks([[]], [[], []])
    with pytest.raises(ValueError):
        score_tracks([[]], [[]], robot_xy_per_cycle=[])
    assert score_tracks([], [])["track_pos_rmse_m"] is None
    assert score_tracks([[]], [np.zeros((0, 5))])["missed_obstacle_s"] == 0.0


def test_samples_just_after_a_true_velocity_jump_are_left_out_of_the_steady_figure():
    # a walker at 1 m/s turns round at cycle 10 (dt 0.1 s); the track follows it 3 cycles late
    truth, tracks = [], []
    x = 0.0
    for k in range(30):
        v = 1.0 if k < 10 else -1.0
        x += 0.1 * v
        truth.append([(x, 0.0, v, 0.0, 0.2)])
        v_est = 1.0 if k < 13 else -1.0
        tracks.append([T(1, (x, 0.0), (v_est, 0.0))])
    fig = score_tracks(tracks, truth, dt_s=0.1, settle_s=0.5)
    assert fig["track_vel_rmse_mps"] == pytest.approx(math.sqrt(3 * 4.0 / 30))  # every sample
    assert fig["vel_samples_after_maneuver"] == 5                              # cycles 10 to 14
    assert fig["track_vel_rmse_steady_mps"] == pytest.approx(0.0, abs=1e-12)
    # a track that stays wrong after the settling time is not excused
    late = [[T(1, tr[0].position, (1.0, 0.0))] for tr in tracks]
    assert score_tracks(late, truth, dt_s=0.1)["track_vel_rmse_steady_mps"] > 1.0
