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
from models.body.mesh import foot_vertex_ids
from models.environment import BoxEnvironment, Environment, Frame, SceneEnvironment
from models.metrics import COLLISION_DEPTH_M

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
    that frame (see the module's doc). In float32 torch: its rounding (< 0.01 mm at 10 m) is
    far inside EXACT_MARGIN_M."""
    v = torch.from_numpy(np.asarray(verts)).float()  # (F, V, 3)
    part = torch.from_numpy(np.asarray(parts, dtype=np.int64))
    n = int(part.max()) + 1
    count = torch.bincount(part, minlength=n).clamp_min(1).float()
    centre = v.new_zeros(v.shape[0], n, 3).index_add_(1, part, v) / count[:, None]
    dist = (v - centre[:, part]).norm(dim=-1)  # (F, V)
    radius = v.new_zeros(v.shape[0], n).scatter_reduce_(
        1, part.expand(v.shape[0], -1), dist, "amax"
    )
    with torch.no_grad():
        at_c = env.sdf(centre.reshape(-1, 3)).reshape(radius.shape)
    far_part = at_c - radius - 2.0 * grid_error_m(env) >= band  # (F, P)
    return far_part[:, part].numpy()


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
    """(F, V, 3) world vertices of a canonical motion (posed and moved in float32, as the
    skinning is: < 1 um at 10 m; then float64 for the exact queries)."""
    with torch.no_grad():
        v = frame.to_world_torch(body.skin(rot6d, root, offsets))
    return v.double().numpy()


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
    h = flat[:, 1].reshape(f, v) - env.floor_y  # height above the floor
    below = np.maximum(-h.min(1), 0.0)  # (F,) the deepest vertex under the floor
    if parts is None:
        query = np.arange(len(flat))
    else:
        query = np.flatnonzero(~_far_parts(env, verts, parts, band))
    grid = env.sdf(torch.from_numpy(flat[query]).float()).double().numpy()
    height, frame_of = h.reshape(-1)[query], query // v
    # per frame: the deepest vertex inside the scene as the grid sees it (above the floor) ...
    grid_depth = below.copy()
    np.maximum.at(grid_depth, frame_of, np.where(height > 0, -grid, 0.0))
    # ... and exactly: the floor is measured analytically, the exact test is for the rest of
    # the scene, on the vertices the grid cannot prove outside
    near = (grid < band) & (np.abs(grid - height) > FLOOR_ONLY_M) & (height > 0)
    depth = below.copy()
    if near.any():
        inside = np.maximum(-exact_sdf(env, flat[query[near]]), 0.0)
        np.maximum.at(depth, frame_of[near], inside)
    soles = np.stack([h[:, ids].min(1) for ids in feet], -1)  # (F, 2)
    lowest = h.min(1)
    return SkinnedReport(
        penetration=depth,
        grid_penetration=grid_depth,
        below_floor_m=float(max(0.0, -lowest.min())),
        unsupported_ratio=float((soles.min(1) > SUPPORT_M).mean()),
        max_hover_m=float(max(0.0, lowest.max())),
        start_sole_m=float(lowest[0]),
    )
