"""The suggestive-path condition (paper 3.1.2): the A* path of the goal joint through the scene
and basis-point-set distances placed along it, both in the canonical frame.

Path: `Environment.end_effector_path` (A* with clearance, shortcut, smoothed, resampled evenly
by arc length to N frames) from the joint's start to its goal. BPS: the scene's fixed basis
(`SceneConfig.bps_*`: 256 points in a 1 m ball) placed at `bps_path_samples` (8) points along
the path, *oriented with the canonical frame* so that the features do not depend on the
world yaw of the start; each entry is the distance (m) to the nearest scene surface.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from models.environment import Environment, Frame
from models.scene.bps import bps_basis, resample_polyline
from models.scene.config import SceneConfig


@dataclass
class PathCondition:
    path: np.ndarray  # (N, 3) canonical
    bps: np.ndarray  # (S, B) meters
    planned: bool  # False: A* found no path and a straight line stands in


def scene_basis(config: SceneConfig) -> np.ndarray:
    return bps_basis(config.bps_points, config.bps_radius_m, config.bps_seed)


def path_condition(
    env: Environment,
    frame: Frame,
    start_c: np.ndarray,
    goal_c: np.ndarray,
    n_frames: int,
    basis: np.ndarray,
    n_samples: int = 8,
    body_height_m: float = 1.70,
    strict: bool = True,
) -> PathCondition:
    """Suggestive path and its BPS features. With strict=False an unplannable goal falls back
    to the straight segment (training episodes); strict=True lets `Unreachable` propagate."""
    from models.scene.errors import InvalidStart, Unreachable

    start_w, goal_w = frame.to_world(start_c), frame.to_world(goal_c)
    try:
        sp = env.end_effector_path(start_w, goal_w, n_frames, body_height_m)
        path_c, planned = frame.to_canonical(sp.points.astype(np.float64)), True
    except (Unreachable, InvalidStart):
        if strict:
            raise
        path_c = resample_polyline(np.stack([start_c, goal_c]), n_frames)
        planned = False
    centers = resample_polyline(path_c, n_samples)
    pts = frame.to_world(centers[:, None, :] + np.asarray(basis, np.float64)[None])
    bps = env.surface_distance(pts).astype(np.float32)
    return PathCondition(path_c.astype(np.float32), bps, planned)
