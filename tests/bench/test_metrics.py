"""The benchmark's metrics (`bench.metrics`), each on a hand-made case."""

import numpy as np
import pytest

from bench import metrics as M


def test_frechet_distance_of_gaussians_matches_the_closed_form():
    rng = np.random.default_rng(0)
    a = rng.normal(0.0, 1.0, (20000, 3))
    b = rng.normal(0.0, 2.0, (20000, 3)) + np.array([3.0, 0.0, 0.0])
    # N(0, I) vs N(m, 4I): |m|^2 + tr(I + 4I - 2 * 2I) = 9 + 3
    assert M.frechet_distance(a, b) == pytest.approx(12.0, rel=0.03)
    assert M.frechet_distance(a, a) == pytest.approx(0.0, abs=1e-6)


def test_joint_error_is_the_mean_euclidean_distance():
    pred = np.zeros((4, 22, 3))
    ref = np.zeros((4, 22, 3))
    ref[..., 0] = 3.0
    ref[..., 1] = 4.0
    assert M.joint_error(pred, ref) == pytest.approx(5.0)
    assert M.joint_error(pred[:, 0], ref[:, 0]) == pytest.approx(5.0)  # a single joint


def test_acceleration_and_jerk_of_known_curves():
    t = np.arange(60)[:, None, None] / 30.0
    const_acc = np.broadcast_to(0.5 * 2.0 * t**2, (60, 22, 3)).copy()  # 2 m/s^2 per axis
    assert M.mean_acceleration(const_acc) == pytest.approx(2.0 * np.sqrt(3), rel=1e-6)
    assert M.mean_jerk(const_acc) == pytest.approx(0.0, abs=1e-6)
    cubic = np.broadcast_to(t**3, (60, 22, 3)).copy()  # jerk 6 m/s^3 per axis
    assert M.mean_jerk(cubic) == pytest.approx(6.0 * np.sqrt(3), rel=1e-6)


def test_path_ratio_of_a_straight_line_and_a_detour():
    line = np.linspace([0, 0, 0], [1, 0, 0], 11)
    assert M.path_ratio(line) == pytest.approx(1.0)
    detour = np.array([[0, 0, 0], [0.5, 0.5, 0], [1, 0, 0]], dtype=float)
    assert M.path_ratio(detour) == pytest.approx(np.sqrt(2))


def test_diversity_is_the_mean_pairwise_distance():
    base = np.zeros((3, 10, 22, 3))
    base[1, ..., 0] = 1.0
    base[2, ..., 0] = 3.0
    assert M.diversity(base) == pytest.approx((1.0 + 3.0 + 2.0) / 3)
    assert M.diversity(base[:1]) == 0.0


def test_foot_skating_counts_sliding_planted_feet_only():
    pos = np.zeros((11, 22, 3))
    pos[:, :, 1] = 0.5
    from models.skeleton import FEET

    for j in FEET:
        pos[:, j, 1] = 0.01
    assert M.foot_skating_ratio(pos, 0.0) == 0.0
    pos[5:, FEET[0], 0] = 0.05 * np.arange(6)  # one planted foot slides 5 cm a frame
    assert M.foot_skating_ratio(pos, 0.0) == pytest.approx(5 / 10)


def test_success_needs_goal_penetration_and_ground():
    assert M.succeeded(0.05, 0.02, True)
    assert not M.succeeded(0.11, 0.02, True)
    assert not M.succeeded(0.05, 0.05, True)
    assert not M.succeeded(0.05, 0.02, False)  # floating to the goal is a failure
