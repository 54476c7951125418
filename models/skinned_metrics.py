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
  vertex whose grid value is larger than that (plus `EXACT_MARGIN_M`) has f(p) > 0. Where a
  scene has thin sheets f is not quite 1-Lipschitz: it is g - half x [the nearest face is a
  sheet's] with g 1-Lipschitz and `half` the sheet's half-thickness (2 cm at 4 cm voxels), so
  f jumps by up to `half` where the nearest face turns from a sheet to a solid, and the band
  grows by `half` there (60 of the 70 real-scene reach episodes have sheets: no report
  changed). The floor is a plane, measured analytically.
- Within the band the report needs each frame's deepest point, not every point's SDF
  (`raise_to_exact_depth`): the exact distance to the nearest triangle (AABB tree) leaves two
  candidates, inside or outside, the grid's 8 lattice values around the point bound the SDF
  (`corner_bounds`), and the winding number runs only where both candidates fit and the
  deeper one could raise the frame's depth (17 % of the band's points on the real scenes).
  Each frame's depth is the one the full evaluation gives: the same report on all 70
  real-scene episodes, the exact part 3.0x faster (0.59 -> 0.20 s a motion, AMD EPYC).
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
from models.kinematics import fk
from models.metrics import COLLISION_DEPTH_M
from models.rotations import sixd_to_matrix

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


def _far_parts(env: Environment, v: torch.Tensor, parts: np.ndarray, band: float) -> np.ndarray:
    """(F, V) bool: vertices whose part the grid proves at least `band` from the scene in
    that frame (see the module's doc), from float32 vertices `v` (F, V, 3): their rounding
    (< 0.01 mm at 10 m) is far inside EXACT_MARGIN_M. The bound holds for any point c with r
    the largest distance of the part's vertices from it, so c's rounding does not matter.
    Computed vertex-major, (V, F x 3) rows: the sums and gathers over the vertices move whole
    rows (0.6x of the same arithmetic frame-major)."""
    part = torch.from_numpy(np.asarray(parts, dtype=np.int64))
    n = int(part.max()) + 1
    f, nv = v.shape[:2]
    count = torch.bincount(part, minlength=n).clamp_min(1).float()
    rows = v.transpose(0, 1).reshape(nv, f * 3)
    centre = rows.new_zeros(n, f * 3).index_add_(0, part, rows) / count[:, None]  # (P, F x 3)
    dist = (rows - centre.index_select(0, part)).view(nv, f, 3).norm(dim=-1)  # (V, F)
    radius = dist.new_zeros(n, f).scatter_reduce_(0, part[:, None].expand(nv, f), dist, "amax")
    with torch.no_grad():
        at_c = env.sdf(centre.view(n, f, 3).transpose(0, 1).reshape(-1, 3)).reshape(f, n)
    far_part = at_c - radius.T - 2.0 * grid_error_m(env) >= band  # (F, P)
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
    band = grid_error_m(env) + EXACT_MARGIN_M
    if isinstance(env, SceneEnvironment):  # the exact SDF's jump at a thin sheet's edge
        sd = _exact(env.scene)
        band += sd.thin_half if sd.thin.any() else 0.0
    return band


def exact_sdf(env: Environment, points: np.ndarray) -> np.ndarray:
    """Exact signed distance (m) of world points (P, 3), floor included."""
    if isinstance(env, BoxEnvironment):
        return env.sdf_numpy(points)
    if isinstance(env, SceneEnvironment):
        return _exact(env.scene)(np.asarray(points, dtype=np.float64))
    raise TypeError(f"no exact SDF for {type(env).__name__}")


def raise_to_exact_depth(
    env: Environment, points: np.ndarray, frame_of: np.ndarray, depth: np.ndarray
) -> None:
    """`depth` (F,) raised, in place, to each frame's deepest exact penetration of `points`
    (P, 3) world, `frame_of` (P,) their frames: what the exact SDF of every point gives, at
    a fraction of its cost in a scene. There f(p) = min(-d, h) where p is occupied, else
    min(d - half x sheet, h): d the distance to the nearest triangle (an AABB query, ~3 us),
    `sheet` whether that triangle is a thin sheet's (`half` its half-thickness), h the height
    above an implicit floor; the winding number (~17 us) says which. G = the same without the
    sheet term is 1-Lipschitz and the grid bounds it (`corner_bounds`): a point whose depth
    cannot exceed its frame's so far is skipped, and of the rest only those where both
    candidates for G fit the bounds and the deeper candidate for f would raise their frame's
    depth get the winding number."""
    if not isinstance(env, SceneEnvironment):
        np.maximum.at(depth, frame_of, np.maximum(-exact_sdf(env, points), 0.0))
        return
    sd = _exact(env.scene)
    p = np.asarray(points, dtype=np.float64)
    to_sheet = sd.sheet_distance(p)
    lo, hi = corner_bounds(env.scene, sd, p, to_sheet)
    # outside, f < 0 only within `half` of a sheet: f >= d - half >= to_sheet - half there
    may = np.maximum(np.maximum(-lo, sd.thin_half - to_sheet), 0.0) > depth[frame_of]
    p, lo, hi, frame_of = p[may], lo[may], hi[may], frame_of[may]
    d, sheet = sd.unsigned(p)
    occupied, free = np.ones(len(p), dtype=bool), np.zeros(len(p), dtype=bool)
    f_in = sd.combine(d, sheet, occupied, p[:, 1])
    f_out = sd.combine(d, sheet, free, p[:, 1])
    g_out = sd.combine(d, free, free, p[:, 1])  # G outside (G inside is f_in)
    can_in, can_out = (f_in >= lo) & (f_in <= hi), (g_out >= lo) & (g_out <= hi)
    known = can_in ^ can_out
    f = np.where(can_in, f_in, f_out)
    np.maximum.at(depth, frame_of[known], np.maximum(-f[known], 0.0))
    deepest = np.maximum(np.maximum(-f_in, -f_out), 0.0)
    ask = ~known & (deepest > depth[frame_of])
    if ask.any():
        f_ask = np.where(sd.occupied(p[ask]), f_in[ask], f_out[ask])
        np.maximum.at(depth, frame_of[ask], np.maximum(-f_ask, 0.0))


def corner_bounds(scene, sd, p: np.ndarray, to_sheet: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) (P,) with lo <= G(p) <= hi, G the scene's exact SDF (`sd`) without the thin
    sheets' half-thickness (1-Lipschitz; the SDF f = G - half x [outside, nearest face a
    sheet's], so G - half <= f <= G), from the grid's values f(c) at the 8 lattice points c
    around each point: f(c) - |c - p| <= G(p) <= f(c) + half' + |c - p|, where half' = half
    only if a sheet can be c's nearest face: then G(c) = f(c) + half is c's distance to a
    sheet, at least `to_sheet` (p's, (P,)) - |c - p|. Each is widened by its float16 rounding
    and, where the grid stores a distance upsampled from its coarser lattice (beyond
    `exact_band_m` of every surface), by 3 voxels. Outside the grid's box, or off the mesh of
    an open floor (where the grid's plane rule, not the mesh, bounds the SDF), (-inf, inf)."""
    spec = scene.spec
    h, shape = spec.voxel, np.asarray(spec.shape)
    values = np.asarray(scene.grid.values).reshape(-1)
    origin = np.asarray(spec.origin)
    i0 = np.clip(np.floor((p - origin) / h), 0, shape - 2).astype(np.int64)
    strides = np.array([shape[1] * shape[2], shape[2], 1])
    lo = np.full(len(p), -np.inf)
    hi = np.full(len(p), np.inf)
    far = scene.config.exact_band_m - 2 * h
    for corner in np.ndindex(2, 2, 2):
        c = i0 + np.asarray(corner)
        fc = values[c @ strides].astype(np.float64)
        r = np.linalg.norm(origin + h * c - p, axis=1)
        slack = 1e-4 + 1e-3 * np.abs(fc) + np.where(np.abs(fc) > far, 3 * h, 0.0)
        half = np.where(fc + sd.thin_half + slack >= to_sheet - r, sd.thin_half, 0.0)
        lo = np.maximum(lo, fc - r - slack)
        hi = np.minimum(hi, fc + half + r + slack)
    untrusted = ~spec.contains(p)
    if scene.open_floor is not None:
        untrusted |= scene.open_floor.off_mesh(p[:, 0], p[:, 2])
    lo[untrusted], hi[untrusted] = -np.inf, np.inf
    return lo, hi


def skinned_world_vertices(
    body: BodyModel, frame: Frame, rot6d: torch.Tensor, root: torch.Tensor, offsets: torch.Tensor
) -> torch.Tensor:
    """(F, V, 3) float32 world vertices of a canonical motion (posed and moved in float32, as
    the skinning is: < 1 um at 10 m; `vertex_report` takes the float64 values the exact
    queries need from it). The frame moves the joints, not the vertices: each joint's global
    rotation and position go to the world before the skinning, whose maps are then the world's
    (the same vertices to float32 rounding, without a pass over the 120 x 13,380 of them)."""
    with torch.no_grad():
        rot = sixd_to_matrix(rot6d)
        off = offsets.to(rot.dtype)
        pos, grot = fk(rot, root.to(rot.dtype), off)
        yaw = frame.rotation_torch(rot.dtype)
        verts = body.skin_from_globals(yaw @ grot, frame.to_world_torch(pos), off)
        return verts.contiguous()  # frame-major, as the report's reads want it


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
    verts: np.ndarray | torch.Tensor,
    feet: list[np.ndarray],
    parts: np.ndarray | None = None,
) -> SkinnedReport:
    """The report of world vertices (F, V, 3) of a body whose feet are the vertex ids `feet`
    (left, right): the pipeline's own skinning (float32 torch: each value is taken to float64
    where the exact queries and the heights need it, the same numbers as a float64 copy of the
    whole array) or a viewer's (float64 numpy, bench/glb_skin.py). `parts` (V,) int: each
    vertex's body part, for culling (None: every vertex is queried)."""
    f, v = verts.shape[:2]
    band = exact_band(env)
    if isinstance(verts, torch.Tensor):
        v32 = verts.detach().float()
        flat32 = v32.reshape(-1, 3)
        y = v32[..., 1].double().numpy()

        def exact_points(ids: np.ndarray) -> np.ndarray:
            return flat32[torch.from_numpy(ids)].double().numpy()
    else:
        flat = np.asarray(verts, dtype=np.float64).reshape(-1, 3)
        flat32 = torch.from_numpy(flat).float()
        v32 = flat32.reshape(f, v, 3)
        y = flat[:, 1].reshape(f, v)

        def exact_points(ids: np.ndarray) -> np.ndarray:
            return flat[ids]

    h = y - env.floor_y  # height above the floor
    below = np.maximum(-h.min(1), 0.0)  # (F,) the deepest vertex under the floor
    if parts is None:
        query = np.arange(f * v)
    else:
        query = np.flatnonzero(~_far_parts(env, v32, parts, band))
    grid = env.sdf(flat32[torch.from_numpy(query)]).double().numpy()
    height, frame_of = h.reshape(-1)[query], query // v
    # per frame: the deepest vertex inside the scene as the grid sees it (above the floor) ...
    grid_depth = below.copy()
    np.maximum.at(grid_depth, frame_of, np.where(height > 0, -grid, 0.0))
    # ... and exactly: the floor is measured analytically, the exact test is for the rest of
    # the scene, on the vertices the grid cannot prove outside
    near = (grid < band) & (np.abs(grid - height) > FLOOR_ONLY_M) & (height > 0)
    depth = below.copy()
    if near.any():
        raise_to_exact_depth(env, exact_points(query[near]), frame_of[near], depth)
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
