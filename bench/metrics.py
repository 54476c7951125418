"""The benchmark's metrics, one place (`goalmotion bench paper`).

The paper's columns (Tables 1 and 4): FID, success, distance to goal, collision-frame ratio,
hand JPE, MJPE, root translation error; and ours: foot skating, mean joint acceleration and
jerk, the wrist path's length over the straight line, diversity, seconds per sample by stage.
Penetration, collision frames and grounding are measured on the skinned body against the scene
(`models.skinned_metrics`); the rest on joint positions (F, 22, 3), metres, 30 fps.

- success: the goal joint within 10 cm of the goal at the goal frame, the deepest skinned
  vertex at most 4 cm inside the scene (the paper's definition) and grounded (at most 5 % of
  frames with no foot on the floor, nothing more than 2 cm below it): a motion that floats
  to its goal does not succeed.
- FID: the Frechet distance between Gaussians fitted to two sets of motion features
  (Heusel et al. 2017, eq. 6): |mu_a - mu_b|^2 + tr(S_a + S_b - 2 (S_a S_b)^1/2), features from
  the motion encoder trained on the training split (`models.fid.encoder`).
- diversity: the mean distance (over frames and joints) between every pair of N motions
  sampled for one request.
"""

from __future__ import annotations

from itertools import combinations

import numpy as np
from scipy import linalg

from models.metrics import foot_skating_ratio, mean_acceleration

SUCCESS_GOAL_M = 0.10
SUCCESS_PENETRATION_M = 0.04

__all__ = [
    "SUCCESS_GOAL_M",
    "SUCCESS_PENETRATION_M",
    "diversity",
    "foot_skating_ratio",
    "frechet_distance",
    "joint_error",
    "mean_acceleration",
    "mean_jerk",
    "path_ratio",
    "succeeded",
]


def frechet_distance(a: np.ndarray, b: np.ndarray) -> float:
    """FID between two feature sets (N, D) and (M, D)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    mu_a, mu_b = a.mean(0), b.mean(0)
    s_a, s_b = np.cov(a, rowvar=False), np.cov(b, rowvar=False)
    root = linalg.sqrtm(s_a @ s_b)
    if not np.isfinite(root).all():  # near-singular product: regularise (as pytorch-fid does)
        eps = 1e-6 * np.eye(len(s_a))
        root = linalg.sqrtm((s_a + eps) @ (s_b + eps))
    root = np.real(root)
    return float(((mu_a - mu_b) ** 2).sum() + np.trace(s_a + s_b - 2 * root))


def joint_error(pred: np.ndarray, ref: np.ndarray) -> float:
    """Mean Euclidean distance over every frame (and joint) of two (F, [J,] 3) arrays: MJPE of
    (F, 22, 3), hand JPE of (F, 3) wrist paths, root translation error of (F, 3) roots."""
    return float(np.linalg.norm(np.asarray(pred) - np.asarray(ref), axis=-1).mean())


def mean_jerk(positions: np.ndarray, fps: float = 30.0) -> float:
    """Mean magnitude of the third difference of joint positions (m/s^3)."""
    p = np.asarray(positions, dtype=np.float64)
    d3 = p[3:] - 3 * p[2:-1] + 3 * p[1:-2] - p[:-3]
    return float(np.linalg.norm(d3, axis=-1).mean() * fps**3) if len(d3) else 0.0


def path_ratio(path: np.ndarray) -> float:
    """Length of a joint's path (F, 3) over the straight line from its start to its end."""
    length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    return length / max(1e-6, float(np.linalg.norm(path[-1] - path[0])))


def diversity(samples: np.ndarray) -> float:
    """Mean pairwise joint distance of N motions (N, F, 22, 3) for one request (0 for one)."""
    pairs = list(combinations(range(len(samples)), 2))
    if not pairs:
        return 0.0
    return float(np.mean([joint_error(samples[i], samples[j]) for i, j in pairs]))


def succeeded(goal_m: float, penetration_m: float, grounded: bool) -> bool:
    return goal_m <= SUCCESS_GOAL_M and penetration_m <= SUCCESS_PENETRATION_M and grounded
