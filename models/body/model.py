"""The skinned body model (stands in for SMPL): `BodyModel` (rest mesh fitted to a skeleton,
linear blend skinning, surface samples, body boxes of a pose) and the shared `load_body`.

All vertex positions are pelvis-relative; the data comes from `models.body.rig.parse_body`.

Shape. `BodyModel.rest_vertices_for(offsets)` fits the rest mesh to any subject's skeleton: the
mesh is scaled uniformly by the ratio s of the subjects' head-to-ankle spans (so head, hands and
feet keep their proportions), then each vertex moves by the weight-blended displacement of its
joints' rest positions (P'_j - s P_j). For a vertex bound to a joint with one bone below it,
the displacement is interpolated along that bone (by the vertex' projection on it), so limbs
and the torso stretch smoothly instead of shifting rigidly. For the body's own offsets the
mesh is unchanged. `offsets_for_height(h)` scales the body's offsets so that its mesh is h tall
(soles to crown); `models.skeleton.scale_offsets` targets the leg-based `standing_height`, which
for this body is 4 cm below the mesh height.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache
from pathlib import Path

import numpy as np
import torch

from models.body.boxes import LOWER_JOINTS, BodyBoxes, fit_body_boxes
from models.body.rig import MAX_INFLUENCES, BodyData, parse_body
from models.kinematics import fk
from models.rotations import sixd_to_matrix
from models.skeleton import JOINT_INDEX, NUM_JOINTS, PARENTS, children, scale_segments


def _segment_child() -> list[int]:
    """For each joint, the child along whose bone its vertices' shape displacement is
    interpolated (-1: the joint's displacement is applied rigidly)."""
    kids = children()
    out = [k[0] if len(k) == 1 else -1 for k in kids]
    out[JOINT_INDEX["spine3"]] = JOINT_INDEX["neck"]
    return out


# ----------------------------------------------------------------------------- torch helpers


def rest_positions_torch(offsets: torch.Tensor) -> torch.Tensor:
    """Rest joint positions (..., 22, 3) from offsets (..., 22, 3), pelvis at the origin."""
    pos: list[torch.Tensor] = []
    for j, p in enumerate(PARENTS):
        pos.append(torch.zeros_like(offsets[..., 0, :]) if p < 0 else pos[p] + offsets[..., j, :])
    return torch.stack(pos, dim=-2)


def _head_ankle_span(rest_joints: torch.Tensor) -> torch.Tensor:
    """Vertical distance (...,) from the lower ankle joint to the head joint at rest."""
    ankles = rest_joints[..., [JOINT_INDEX["left_ankle"], JOINT_INDEX["right_ankle"]], 1]
    return rest_joints[..., JOINT_INDEX["head"], 1] - ankles.min(dim=-1).values


def _barycentric(tri: torch.Tensor, bary: np.ndarray) -> torch.Tensor:
    """Points (..., n, 3) from triangle corners (..., n, 3, 3) and barycentrics (n, 3)."""
    w = torch.as_tensor(bary, dtype=tri.dtype, device=tri.device)
    return (w[..., None] * tri).sum(dim=-2)


def joint_transforms(
    global_rot: torch.Tensor, positions: torch.Tensor, offsets: torch.Tensor
) -> torch.Tensor:
    """(..., 22, 3, 4): each joint's rest-to-posed affine map [R_j | p_j - R_j rest_j]."""
    rest_j = rest_positions_torch(offsets)  # (..., 22, 3)
    trans = positions - (global_rot @ rest_j[..., None])[..., 0]
    return torch.cat([global_rot, trans[..., None]], dim=-1)


def apply_lbs(mats: torch.Tensor, basis: torch.Tensor, axis: int | None = None) -> torch.Tensor:
    """Posed points (..., V, 3) (`axis`: that coordinate, (..., V)) from joint maps (..., 22,
    3, 4) and an LBS basis (V, 88) or (..., V, 88). With one basis for the whole batch this is
    a single (B * 3, 88) @ (88, V) GEMM: 2x faster than blending matrices per vertex and
    applying them, and 5-7x faster than a broadcast matmul of the weights with every frame's
    matrices (its inner sizes, 22 and 12, are tiny)."""
    rows = mats if axis is None else mats[..., axis : axis + 1, :]  # (..., 22, R, 4)
    m = rows.transpose(-3, -2).flatten(-2)  # (..., R, 88), index j * 4 + k
    if basis.dim() == 2:
        out = (m.reshape(-1, m.shape[-1]) @ basis.T).reshape(*m.shape[:-1], basis.shape[0])
    else:
        out = m @ basis.transpose(-1, -2)  # (..., R, V), batched bases broadcast
    return out[..., 0, :] if axis is not None else out.transpose(-1, -2)


@dataclass(frozen=True)
class SurfaceSamples:
    """Fixed points on the mesh surface: face index and barycentric coordinates."""

    face_index: np.ndarray  # (n,) int64
    barycentric: np.ndarray  # (n, 3)


# ----------------------------------------------------------------------------- the model


class BodyModel:
    """The skinned body: `load_body(get_settings().body_dir)` (shared) or `BodyModel.load(...)`.

    All vertex positions are pelvis-relative in the rest pose; the floor is at
    y = -pelvis_height for the body's own offsets.
    """

    def __init__(self, data: BodyData) -> None:
        self.data = data
        self._tensors: dict[tuple[str, torch.dtype, torch.device], torch.Tensor] = {}

    @classmethod
    def load(cls, body_dir: Path) -> BodyModel:
        """Parse the body files (about 0.4 s, so nothing is cached on disk)."""
        return cls(parse_body(body_dir))

    # --- plain data
    @property
    def rest_vertices(self) -> np.ndarray:
        """(V, 3) T-pose vertices, pelvis at the origin."""
        return self.data.rest_vertices

    @property
    def faces(self) -> np.ndarray:
        """(T, 3) triangle vertex indices."""
        return self.data.faces

    @property
    def rest_offsets(self) -> np.ndarray:
        """(22, 3) the body's own rest offsets (bone vectors of its T-pose), meters."""
        return self.data.rest_offsets

    @property
    def rest_joints(self) -> np.ndarray:
        """(22, 3) the body's own rest joint positions, pelvis at the origin."""
        return self.data.rest_joints

    @property
    def rest_root_translation(self) -> np.ndarray:
        """(3,) root translation that stands the rest body on y = 0."""
        return np.array([0.0, self.data.pelvis_height, 0.0])

    @property
    def joint_indices(self) -> np.ndarray:
        """(V, 4) int64 joints influencing each vertex (unused slots have weight 0)."""
        return self.data.joint_indices

    @property
    def vertex_weights(self) -> np.ndarray:
        """(V, 4) skin weights, rows sum to 1."""
        return self.data.vertex_weights

    @property
    def num_vertices(self) -> int:
        return len(self.data.rest_vertices)

    @cached_property
    def mesh_height(self) -> float:
        """Rest mesh height (soles to crown), meters."""
        y = self.data.rest_vertices[:, 1]
        return float(y.max() - y.min())

    @cached_property
    def dense_weights(self) -> np.ndarray:
        """(V, 22) skin weights as a dense matrix."""
        out = np.zeros((self.num_vertices, NUM_JOINTS))
        np.add.at(
            out, (np.arange(self.num_vertices)[:, None], self.joint_indices), self.vertex_weights
        )
        return out

    @cached_property
    def lower_mask(self) -> np.ndarray:
        """(V,) True where the dominant joint is the pelvis or a leg joint."""
        lower = np.array([JOINT_INDEX[n] for n in LOWER_JOINTS])
        return np.isin(self.joint_indices[:, 0], lower)

    @cached_property
    def _shape_matrix(self) -> np.ndarray:
        """(V, 22): a vertex' shape displacement is this matrix times the joints' ones."""
        seg_child = _segment_child()
        rest, joints = self.data.rest_vertices, self.data.rest_joints
        out = np.zeros((self.num_vertices, NUM_JOINTS))
        rows = np.arange(self.num_vertices)
        for k in range(MAX_INFLUENCES):
            j = self.joint_indices[:, k]
            w = self.vertex_weights[:, k]
            c = np.asarray(seg_child)[j]
            bone = np.where((c >= 0)[:, None], joints[np.maximum(c, 0)] - joints[j], 0.0)
            length2 = np.maximum((bone**2).sum(axis=1), 1e-12)
            t = np.clip(((rest - joints[j]) * bone).sum(axis=1) / length2, 0.0, 1.0)
            t = np.where(c >= 0, t, 0.0)
            np.add.at(out, (rows, j), w * (1.0 - t))
            np.add.at(out, (rows, np.maximum(c, 0)), w * t)
        return out

    def tensor(self, name: str, like: torch.Tensor) -> torch.Tensor:
        """A model array (attribute `name`) as a tensor with `like`'s dtype and device."""
        key = (name, like.dtype, like.device)
        if key not in self._tensors:
            self._tensors[key] = torch.as_tensor(
                np.asarray(getattr(self, name)), dtype=like.dtype, device=like.device
            )
        return self._tensors[key]

    # --- shape
    def offsets_for_height(
        self, height_m: float, segment_scales: dict[str, float] | None = None
    ) -> np.ndarray:
        """The body's offsets scaled so that its mesh is `height_m` tall (soles to crown), then
        per-segment scales (names from `models.skeleton.SEGMENTS`)."""
        return scale_segments(self.rest_offsets * (height_m / self.mesh_height), segment_scales)

    def rest_vertices_for(
        self, offsets: torch.Tensor, vertex_ids: np.ndarray | None = None
    ) -> torch.Tensor:
        """Rest (T-pose) mesh (..., V, 3) fitted to offsets (..., 22, 3); pelvis at the origin.
        With `vertex_ids`, only those vertices (..., len(vertex_ids), 3).

        Uniform scale by the head-to-ankle span ratio, then the weight-blended (and along-bone
        interpolated) displacement of the joints' rest positions; see the module docstring.
        """
        own = self.tensor("rest_joints", offsets)
        new = rest_positions_torch(offsets)
        s = (_head_ankle_span(new) / _head_ankle_span(own))[..., None, None]
        disp = new - s * own  # (..., 22, 3)
        rest = self.tensor("rest_vertices", offsets)
        shape = self.tensor("_shape_matrix", offsets)
        if vertex_ids is not None:
            rest, shape = rest[vertex_ids], shape[vertex_ids]
        return s * rest + shape @ disp

    def floor_height(self, offsets: torch.Tensor) -> torch.Tensor:
        """(...,) root height that puts the soles of the rest mesh for `offsets` on y = 0."""
        return -self.rest_vertices_for(offsets)[..., 1].min(dim=-1).values

    # --- skinning
    def skin(
        self,
        rotations: torch.Tensor,
        root_translation: torch.Tensor,
        offsets: torch.Tensor | np.ndarray | None = None,
        vertex_ids: np.ndarray | None = None,
    ) -> torch.Tensor:
        """Linear blend skinning: vertices (..., V, 3) for local rotations (..., 22, 3, 3) or
        6D (..., 22, 6), root translation (..., 3) and rest offsets (22, 3) or (..., 22, 3)
        broadcastable to the pose batch (default: the body's own). Differentiable. With
        `vertex_ids`, only those vertices are skinned."""
        return self.skin_with_joints(rotations, root_translation, offsets, vertex_ids)[0]

    def skin_with_joints(
        self,
        rotations: torch.Tensor,
        root_translation: torch.Tensor,
        offsets: torch.Tensor | np.ndarray | None = None,
        vertex_ids: np.ndarray | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Like `skin`, also returning the joint positions (..., 22, 3) and global rotations
        (..., 22, 3, 3)."""
        rot = sixd_to_matrix(rotations) if rotations.shape[-1] == 6 else rotations
        if offsets is None:
            offsets = self.rest_offsets
        off = torch.as_tensor(offsets, dtype=rot.dtype, device=rot.device)
        positions, global_rot = fk(rot, root_translation.to(rot.dtype), off)
        verts = self.skin_from_globals(global_rot, positions, off, vertex_ids)
        return verts, positions, global_rot

    def skin_from_globals(
        self,
        global_rot: torch.Tensor,
        positions: torch.Tensor,
        offsets: torch.Tensor,
        vertex_ids: np.ndarray | None = None,
        axis: int | None = None,
    ) -> torch.Tensor:
        """LBS from FK output: global rotations (..., 22, 3, 3), joint positions (..., 22, 3)
        and the rest offsets they were computed with -> (..., V, 3); `axis` (0, 1, 2): that
        coordinate alone, (..., V), a third of the work (the feet's heights)."""
        basis = self.lbs_basis(offsets, vertex_ids)
        return apply_lbs(joint_transforms(global_rot, positions, offsets), basis, axis)

    def lbs_basis(self, offsets: torch.Tensor, vertex_ids: np.ndarray | None = None):
        """(..., V, 22 * 4): w_vj * (rest_v, 1) per vertex and joint, the rest mesh fitted to
        `offsets`. LBS is linear in it: v = sum_j w_vj M_j (rest_v, 1) = M (flattened
        (3, 22 * 4)) @ basis_v, one GEMM for every frame and vertex (`apply_lbs`)."""
        rest_v = self.rest_vertices_for(offsets, vertex_ids)  # (..., V, 3)
        w = self.tensor("dense_weights", offsets)  # (V, 22)
        if vertex_ids is not None:
            w = w[vertex_ids]
        rest_h = torch.cat([rest_v, torch.ones_like(rest_v[..., :1])], dim=-1)  # (..., V, 4)
        return (w[..., :, :, None] * rest_h[..., :, None, :]).flatten(-2)

    # --- surface samples and boxes
    def sample_surface_points(self, n: int, seed: int = 0) -> SurfaceSamples:
        """n area-weighted points on the rest mesh (deterministic for a seed)."""
        tri = self.rest_vertices[self.faces]  # (T, 3, 3)
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        rng = np.random.default_rng(seed)
        face = rng.choice(len(area), size=n, p=area / area.sum())
        r1, r2 = rng.random(n), rng.random(n)
        sq = np.sqrt(r1)
        bary = np.stack([1.0 - sq, sq * (1.0 - r2), sq * r2], axis=1)
        return SurfaceSamples(face.astype(np.int64), bary)

    def surface_points(self, vertices: torch.Tensor, samples: SurfaceSamples) -> torch.Tensor:
        """Positions (..., n, 3) of surface samples on (posed) vertices (..., V, 3)."""
        corners = torch.as_tensor(self.faces[samples.face_index], device=vertices.device)
        return _barycentric(vertices[..., corners, :], samples.barycentric)

    def skin_surface_points(
        self,
        samples: SurfaceSamples,
        rotations: torch.Tensor,
        root_translation: torch.Tensor,
        offsets: torch.Tensor | np.ndarray | None = None,
    ) -> torch.Tensor:
        """Posed surface samples (..., n, 3), skinning only the vertices they need."""
        rot = sixd_to_matrix(rotations) if rotations.shape[-1] == 6 else rotations
        off = torch.as_tensor(
            self.rest_offsets if offsets is None else offsets, dtype=rot.dtype, device=rot.device
        )
        positions, global_rot = fk(rot, root_translation.to(rot.dtype), off)
        return self.surface_points_from_globals(samples, global_rot, positions, off)

    def surface_points_from_globals(
        self,
        samples: SurfaceSamples,
        global_rot: torch.Tensor,
        positions: torch.Tensor,
        offsets: torch.Tensor,
    ) -> torch.Tensor:
        """Like `skin_surface_points`, from FK output (global rotations (..., 22, 3, 3), joint
        positions (..., 22, 3)): for callers that need the joints too (one FK, not two)."""
        basis = self.surface_basis(samples, offsets)
        return apply_lbs(joint_transforms(global_rot, positions, offsets), basis)

    def surface_basis(self, samples: SurfaceSamples, offsets: torch.Tensor) -> torch.Tensor:
        """The LBS basis (`lbs_basis`) of surface samples (..., n, 88): the barycentric blend
        of their corners' (LBS is linear in it, so posing it is posing the samples)."""
        ids, inverse = np.unique(self.faces[samples.face_index], return_inverse=True)
        basis = self.lbs_basis(offsets, ids)  # (..., U, 88)
        corners = torch.as_tensor(inverse.reshape(-1, 3), device=basis.device)
        w = torch.as_tensor(samples.barycentric, dtype=basis.dtype, device=basis.device)
        return (w[..., None] * basis[..., corners, :]).sum(dim=-2)

    def boxes(
        self,
        rotations: torch.Tensor,
        root_translation: torch.Tensor,
        offsets: torch.Tensor | np.ndarray | None = None,
    ) -> BodyBoxes:
        """Upper / lower body boxes of a pose (skins it, then `fit_body_boxes`)."""
        verts, _, global_rot = self.skin_with_joints(rotations, root_translation, offsets)
        return fit_body_boxes(verts, global_rot, self.lower_mask)


@lru_cache(maxsize=2)
def load_body(body_dir: Path) -> BodyModel:
    """Shared BodyModel for a body folder (pass `get_settings().body_dir`)."""
    return BodyModel.load(body_dir)
