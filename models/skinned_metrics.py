"""Metrics on what the user receives: every vertex of the skinned body, every frame, against
the scene's exact geometry, the floor included (`max_penetration_m`, the collision frames, the
grounding figures and success all come from here).

- Penetration: a vertex's depth inside the scene = -SDF where the exact signed distance is
  negative (`models.scene.sdf.SignedDistance`: the distance to the nearest triangle, the sign by
  per-part winding numbers and the room-shell rule of ingest) and the depth below the floor.
  The exact evaluation is costly (libigl's winding numbers: ~10 us a point near a surface),
  so it runs only on the vertices that the SDF grid cannot prove outside (`exact_band`): the
  grid holds the exact SDF f at its lattice points (to float16 rounding), f is 1-Lipschitz,
  and the trilinear weights' mean distance to a cell's corners is at most sqrt(3)/2 voxel
  (sum_axes t(1-t) <= 3/4 voxel^2, then Jensen), so grid(p) <= f(p) + sqrt(3)/2 voxel: a
  vertex whose grid value is larger than that (plus `EXACT_MARGIN_M`) has f(p) > 0. At 4 cm
  that band is 4.0 cm instead of the former fixed 12 cm: a third of the winding numbers on a
  reach beside a kitchen counter, the same report. The floor is a plane, measured
  analytically.
- Culling (`parts`: each vertex's body part): the same bound proves whole parts far from the
  scene without querying their vertices. With c a part's centroid in a frame and r its
  radius there, every vertex v of it has grid(v) >= f(v) - sqrt(3)/2 voxel >= f(c) - r -
  sqrt(3)/2 voxel >= grid(c) - r - sqrt(3) voxel; where that is at least the band, no vertex
  of the part can be near or inside, and its grid values are not needed (a reach: about three
  quarters of the 1.6 M vertex-frames). The report is the same as without culling.
- Grounding: the lowest vertex of each foot above the floor per frame; a frame is unsupported
  when neither foot is within `SUPPORT_M` of it; `max_hover_m` is the highest the body's lowest
  vertex gets above the floor (a body in mid-air); `below_floor_m` the deepest vertex under it.

`GROUNDED` thresholds (no-support frames <= 5 %, nothing more than 2 cm below the floor) are
part of success in every benchmark.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import torch

from models.body import BodyModel
from models.environment import BoxEnvironment, Environment, Frame, SceneEnvironment
from models.metrics import COLLISION_DEPTH_M
from models.stage2.grounding import foot_vertex_ids

EXACT_MARGIN_M = 0.005  # on top of the grid's error bound (float16 rounding: < 0.1 mm)
BOX_BAND_M = 0.002  # procedural boxes: their "grid" is the analytic SDF in float32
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


def body_parts(body: BodyModel) -> np.ndarray:
    """(V,) each vertex's part: the joint with its largest skin weight."""
    return np.asarray(body.dense_weights).argmax(1)


def _far_parts(env: Environment, verts: np.ndarray, parts: np.ndarray, band: float) -> np.ndarray:
    """(F, V) bool: vertices whose part the grid proves at least `band` from the scene in
    that frame (see the module's doc)."""
    order = np.argsort(parts, kind="stable")
    _, start = np.unique(parts[order], return_index=True)
    count = np.diff(np.r_[start, len(order)])
    v = verts[:, order]  # (F, V, 3), grouped by part
    centre = np.add.reduceat(v, start, axis=1) / count[None, :, None]  # (F, P, 3)
    dist = np.linalg.norm(v - np.repeat(centre, count, axis=1), axis=-1)
    radius = np.maximum.reduceat(dist, start, axis=1)  # (F, P)
    at_c = env.sdf(torch.from_numpy(centre.reshape(-1, 3)).float()).double().numpy()
    slack = 2.0 * grid_error_m(env)
    far_part = at_c.reshape(radius.shape) - radius - slack >= band  # (F, P)
    out = np.empty(verts.shape[:2], dtype=bool)
    out[:, order] = np.repeat(far_part, count, axis=1)
    return out


def grid_error_m(env: Environment) -> float:
    """The most the grid SDF can differ from the exact one at a point (m)."""
    if isinstance(env, BoxEnvironment):
        return 0.0
    if isinstance(env, SceneEnvironment):
        return 0.5 * math.sqrt(3.0) * env.scene.spec.voxel
    raise TypeError(f"no grid error bound for {type(env).__name__}")


def exact_band(env: Environment) -> float:
    """The grid SDF below which a point may be inside the scene (see the module's doc)."""
    if isinstance(env, BoxEnvironment):
        return BOX_BAND_M
    return grid_error_m(env) + EXACT_MARGIN_M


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
    return vertex_report(env, verts, foot_vertex_ids(body), body_parts(body))


def vertex_report(
    env: Environment,
    verts: np.ndarray,
    feet: list[np.ndarray],
    parts: np.ndarray | None = None,
) -> SkinnedReport:
    """The report of world vertices (F, V, 3) of a body whose feet are the vertex ids `feet`
    (left, right): the pipeline's own skinning or a viewer's (bench/glb_skin.py). `parts`
    (V,) int: each vertex's body part, for culling (None: every vertex is queried)."""
    f, v = verts.shape[:2]
    band = exact_band(env)
    flat = np.asarray(verts, dtype=np.float64).reshape(-1, 3)
    height = flat[:, 1] - env.floor_y
    grid = np.full(len(flat), np.inf)
    query = np.ones(len(flat), dtype=bool)
    if parts is not None:
        query = ~_far_parts(env, np.asarray(verts, dtype=np.float64), parts, band).reshape(-1)
    grid[query] = env.sdf(torch.from_numpy(flat[query]).float()).double().numpy()
    below = np.maximum(-height, 0.0)
    # the floor is measured analytically; the exact test is for the rest of the scene
    near = (grid < band) & (np.abs(grid - height) > FLOOR_ONLY_M) & (height > 0)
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
