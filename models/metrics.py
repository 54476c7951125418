"""Motion metrics against a scene, with the body model (the figures every result carries).

- dist_to_goal_m: per goal, the distance of the goal joint at the goal frame to the goal.
- max_penetration_m: the deepest body surface sample inside scene geometry over all frames
  (surface samples of the skinned body model, scene SDF). Samples within `floor_band_m` of the
  floor are not counted: standing on the floor is not a collision.
- collision_frame_ratio: frames whose deepest sample is > 5 cm inside (the paper's criterion).
- foot_skating_ratio: frames where a foot joint (ankle or toe) is within 5 cm of the floor and
  moves > 2.5 cm horizontally to the next frame (GMD's definition), either foot.
- mean_acceleration: mean joint acceleration (m/s^2), a jitter figure for the benchmarks.
"""

from __future__ import annotations

import numpy as np
import torch

from models.body.model import BodyModel, SurfaceSamples
from models.environment import Environment, Frame
from models.skeleton import FEET

COLLISION_DEPTH_M = 0.05
SKATE_HEIGHT_M = 0.05
SKATE_STEP_M = 0.025


def penetration_per_frame(
    env: Environment,
    frame: Frame,
    body: BodyModel,
    samples: SurfaceSamples,
    rot6d: torch.Tensor,
    root: torch.Tensor,
    offsets: torch.Tensor,
    floor_band_m: float = 0.03,
) -> np.ndarray:
    """(F,) deepest penetration (m, >= 0) per frame; canonical motion, world scene."""
    with torch.no_grad():
        pts = body.skin_surface_points(samples, rot6d, root, offsets)  # (F, P, 3)
        w = frame.to_world_torch(pts.float())
        d = env.sdf(w)
        above = w[..., 1] > env.floor_y + floor_band_m
        pen = torch.where(above, (-d).clamp_min(0), torch.zeros_like(d))
    return pen.amax(-1).numpy()


def foot_skating_ratio(positions: np.ndarray, floor_y: float) -> float:
    """positions (F, 22, 3) world."""
    feet = positions[:, list(FEET)]  # (F, 4, 3)
    low = feet[:-1, :, 1] - floor_y < SKATE_HEIGHT_M
    step = np.linalg.norm(feet[1:, :, [0, 2]] - feet[:-1, :, [0, 2]], axis=-1)
    return float(((low & (step > SKATE_STEP_M)).any(-1)).mean()) if len(step) else 0.0


def mean_acceleration(positions, fps: float = 30.0) -> float:
    """Mean acceleration magnitude (m/s^2) of joint positions (F, J, 3), numpy or torch."""
    p = np.asarray(positions, dtype=np.float64)
    return float(np.linalg.norm(p[2:] - 2 * p[1:-1] + p[:-2], axis=-1).mean() * fps**2)
