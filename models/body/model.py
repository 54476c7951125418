"""The skinned body model (stands in for SMPL): `BodyModel` (`models.body.mesh.BodyMesh` plus
batched, differentiable torch skinning: rest mesh fitted to a skeleton, linear blend skinning,
surface samples, body boxes of a pose) and the shared `load_body`.

All vertex positions are pelvis-relative; the data comes from `models.body.rig.parse_body`;
the shape fitting is described in `models.body.mesh`.
"""

from __future__ import annotations

from functools import cached_property, lru_cache
from pathlib import Path

import numpy as np
import torch

from models.body.boxes import LOWER_JOINTS, BodyBoxes, fit_body_boxes
from models.body.mesh import BodyMesh, SurfaceSamples
from models.body.rig import BodyData
from models.kinematics import fk
from models.rotations import sixd_to_matrix
from models.skeleton import JOINT_INDEX, PARENTS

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


# ----------------------------------------------------------------------------- the model


class BodyModel(BodyMesh):
    """The skinned body: `load_body(get_settings().body_dir)` (shared) or `BodyModel.load(...)`.

    All vertex positions are pelvis-relative in the rest pose; the floor is at
    y = -pelvis_height for the body's own offsets.
    """

    def __init__(self, data: BodyData) -> None:
        super().__init__(data)
        self._tensors: dict[tuple[str, torch.dtype, torch.device], torch.Tensor] = {}

    @cached_property
    def lower_mask(self) -> np.ndarray:
        """(V,) True where the dominant joint is the pelvis or a leg joint."""
        lower = np.array([JOINT_INDEX[n] for n in LOWER_JOINTS])
        return np.isin(self.joint_indices[:, 0], lower)

    def tensor(self, name: str, like: torch.Tensor) -> torch.Tensor:
        """A model array (attribute `name`) as a tensor with `like`'s dtype and device."""
        key = (name, like.dtype, like.device)
        if key not in self._tensors:
            self._tensors[key] = torch.as_tensor(
                np.asarray(getattr(self, name)), dtype=like.dtype, device=like.device
            )
        return self._tensors[key]

    # --- shape
    def rest_vertices_for(
        self, offsets: torch.Tensor, vertex_ids: np.ndarray | None = None
    ) -> torch.Tensor:
        """Rest (T-pose) mesh (..., V, 3) fitted to offsets (..., 22, 3); pelvis at the origin.
        With `vertex_ids`, only those vertices (..., len(vertex_ids), 3).

        Uniform scale by the head-to-ankle span ratio, then the weight-blended (and along-bone
        interpolated) displacement of the joints' rest positions (`models.body.mesh`; the
        batched torch form of `rest_vertices_np`).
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
