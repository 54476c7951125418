"""Metrics on what the user receives: every vertex of the skinned body, every frame, against
the scene's exact geometry, the floor included (`max_penetration_m`, the collision frames, the
grounding figures and success all come from here).

- Penetration: a vertex's depth inside the scene = -SDF where the exact signed distance is
  negative (`models.scene.sdf.SignedDistance`: the distance to the nearest triangle, the sign by
  per-part winding numbers and the room-shell rule of ingest) and the depth below the floor.
  The exact evaluation is costly, so it runs on the vertices the SDF grid puts within
  `EXACT_BAND_M` of a surface other than the floor (the grid's error is about a voxel; farther
  vertices cannot be inside); the floor is a plane and is measured analytically.
- Grounding: the lowest vertex of each foot above the floor per frame; a frame is unsupported
  when neither foot is within `SUPPORT_M` of it; `max_hover_m` is the highest the body's lowest
  vertex gets above the floor (a body in mid-air); `below_floor_m` the deepest vertex under it.

`GROUNDED` thresholds (no-support frames <= 5 %, nothing more than 2 cm below the floor) are
part of success in every benchmark.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import torch

from models.body import BodyModel
from models.environment import BoxEnvironment, Environment, Frame, SceneEnvironment
from models.metrics import COLLISION_DEPTH_M
from models.stage2.grounding import foot_vertex_ids

EXACT_BAND_M = 0.12  # grid SDF below this -> exact evaluation
FLOOR_ONLY_M = 0.01  # grid SDF within this of the height above the floor: the floor is nearest
SUPPORT_M = 0.03  # a foot within this of the floor supports the body
MAX_UNSUPPORTED = 0.05  # grounded: at most this share of frames without a supporting foot
MAX_BELOW_FLOOR_M = 0.02  # grounded: no vertex deeper than this below the floor


@dataclass
class SkinnedReport:
    penetration: np.ndarray  # (F,) deepest vertex inside the scene or below the floor (m)
    grid_penetration: np.ndarray  # (F,) the same read off the SDF grid (guidance's view)
    below_floor_m: float
    unsupported_ratio: float
    max_hover_m: float
    start_sole_m: float  # lowest vertex above the floor at frame 0

    @property
    def max_penetration_m(self) -> float:
        return float(self.penetration.max()) if len(self.penetration) else 0.0

    @property
    def collision_frame_ratio(self) -> float:
        return float((self.penetration > COLLISION_DEPTH_M).mean())

    @property
    def grounded(self) -> bool:
        return self.unsupported_ratio <= MAX_UNSUPPORTED and self.below_floor_m <= MAX_BELOW_FLOOR_M

    def as_dict(self) -> dict:
        return {
            "max_penetration_m": round(self.max_penetration_m, 4),
            "collision_frame_ratio": round(self.collision_frame_ratio, 4),
            "grid_max_penetration_m": round(float(self.grid_penetration.max()), 4),
            "below_floor_m": round(self.below_floor_m, 4),
            "unsupported_frame_ratio": round(self.unsupported_ratio, 4),
            "max_hover_m": round(self.max_hover_m, 4),
            "start_sole_m": round(self.start_sole_m, 4),
            "grounded": self.grounded,
        }


@lru_cache(maxsize=8)
def _exact(scene) -> object:
    """The exact signed distance of a cached scene, rebuilt from its stored parts."""
    from models.scene.parts import Parts
    from models.scene.sdf import SignedDistance

    kind = np.asarray(scene.arrays["face_kind"]).astype(np.int32)
    parts = Parts(
        np.asarray(scene.faces, dtype=np.int64), kind, np.arange(kind.max() + 1, dtype=np.uint8)
    )
    return SignedDistance(
        np.asarray(scene.vertices), parts, scene.floor, scene.config, voxel=scene.spec.voxel
    )


def exact_sdf(env: Environment, points: np.ndarray) -> np.ndarray:
    """Exact signed distance (m) of world points (P, 3), floor included."""
    if isinstance(env, BoxEnvironment):
        return env.sdf_numpy(points)
    if isinstance(env, SceneEnvironment):
        return _exact(env.scene)(np.asarray(points, dtype=np.float64))
    raise TypeError(f"no exact SDF for {type(env).__name__}")


def skinned_world_vertices(
    body: BodyModel, frame: Frame, rot6d: torch.Tensor, root: torch.Tensor, offsets: torch.Tensor
) -> np.ndarray:
    """(F, V, 3) world vertices of a canonical motion."""
    with torch.no_grad():
        v = body.skin(rot6d, root, offsets)
    return frame.to_world(v.double().numpy())


def skinned_report(
    env: Environment,
    frame: Frame,
    body: BodyModel,
    rot6d: torch.Tensor,
    root: torch.Tensor,
    offsets: torch.Tensor,
) -> SkinnedReport:
    """The report of a canonical motion on `body` in `env` (world)."""
    verts = skinned_world_vertices(body, frame, rot6d, root, offsets)
    return vertex_report(env, verts, foot_vertex_ids(body))


def vertex_report(env: Environment, verts: np.ndarray, feet: list[np.ndarray]) -> SkinnedReport:
    """The report of world vertices (F, V, 3) of a body whose feet are the vertex ids `feet`
    (left, right): the pipeline's own skinning or a viewer's (bench/glb_skin.py)."""
    f, v = verts.shape[:2]
    flat = np.asarray(verts, dtype=np.float64).reshape(-1, 3)
    height = flat[:, 1] - env.floor_y
    grid = env.sdf(torch.from_numpy(flat).float()).double().numpy()
    below = np.maximum(-height, 0.0)
    # the floor is measured analytically; the exact test is for the rest of the scene
    near = (grid < EXACT_BAND_M) & (np.abs(grid - height) > FLOOR_ONLY_M) & (height > 0)
    depth = np.zeros(len(flat))
    if near.any():
        depth[near] = np.maximum(-exact_sdf(env, flat[near]), 0.0)
    depth = np.maximum(depth, below).reshape(f, v)
    grid_depth = np.maximum(np.where(height > 0, -grid, 0.0), 0.0)
    grid_depth = np.maximum(grid_depth, below).reshape(f, v)
    h = height.reshape(f, v)
    soles = np.stack([h[:, ids].min(1) for ids in feet], -1)  # (F, 2)
    lowest = h.min(1)
    return SkinnedReport(
        penetration=depth.max(1),
        grid_penetration=grid_depth.max(1),
        below_floor_m=float(max(0.0, -lowest.min())),
        unsupported_ratio=float((soles.min(1) > SUPPORT_M).mean()),
        max_hover_m=float(max(0.0, lowest.max())),
        start_sole_m=float(lowest[0]),
    )
