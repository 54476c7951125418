"""The body as plain arrays, without torch: `BodyMesh` (the rest mesh, its skin weights, shape
fitting, one pose skinned) and `load_body_mesh`. The API process validates jobs and writes glb
with it; `models.body.model.BodyModel` extends it with the batched, differentiable skinning the
samplers use.

Shape. `rest_vertices_np(offsets)` (and the torch `BodyModel.rest_vertices_for`) fits the rest
mesh to any subject's skeleton: the mesh is scaled uniformly by the ratio s of the subjects'
head-to-ankle spans (so head, hands and feet keep their proportions), then each vertex moves by
the weight-blended displacement of its joints' rest positions (P'_j - s P_j). For a vertex
bound to a joint with one bone below it, the displacement is interpolated along that bone (by
the vertex' projection on it), so limbs and the torso stretch smoothly instead of shifting
rigidly. For the body's own offsets the mesh is unchanged. `offsets_for_height(h)` scales the
body's offsets so that its mesh is h tall (soles to crown); `models.skeleton.scale_offsets`
targets the leg-based `standing_height`, which for this body is 4 cm below the mesh height.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache
from pathlib import Path
from typing import Self

import numpy as np

from models import posing
from models.body.rig import MAX_INFLUENCES, BodyData, load_body_data
from models.skeleton import (
    JOINT_INDEX,
    NUM_JOINTS,
    children,
    rest_positions,
    scale_segments,
)

SIDES = ("left", "right")


def _segment_child() -> list[int]:
    """For each joint, the child along whose bone its vertices' shape displacement is
    interpolated (-1: the joint's displacement is applied rigidly)."""
    kids = children()
    out = [k[0] if len(k) == 1 else -1 for k in kids]
    out[JOINT_INDEX["spine3"]] = JOINT_INDEX["neck"]
    return out


def head_ankle_span(rest_joints: np.ndarray) -> np.ndarray:
    """Vertical distance (...,) from the lower ankle joint to the head joint at rest."""
    ankles = rest_joints[..., [JOINT_INDEX["left_ankle"], JOINT_INDEX["right_ankle"]], 1]
    return rest_joints[..., JOINT_INDEX["head"], 1] - ankles.min(axis=-1)


@dataclass(frozen=True)
class SurfaceSamples:
    """Fixed points on the mesh surface: face index and barycentric coordinates."""

    face_index: np.ndarray  # (n,) int64
    barycentric: np.ndarray  # (n, 3)


class BodyMesh:
    """The rigged body mesh as arrays: `load_body_mesh(get_settings().body_dir)` (shared).

    All vertex positions are pelvis-relative in the rest pose; the floor is at
    y = -pelvis_height for the body's own offsets.
    """

    def __init__(self, data: BodyData) -> None:
        self.data = data

    @classmethod
    def load(cls, body_dir: Path, cache_dir: Path | None = None) -> Self:
        """The body from its files (`load_body_data`: parsed once, then read from
        `cache_dir`, default the settings' cache folder)."""
        from models.settings import get_settings

        return cls(load_body_data(body_dir, cache_dir or get_settings().cache_dir / "body"))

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

    # --- shape
    def offsets_for_height(
        self, height_m: float, segment_scales: dict[str, float] | None = None
    ) -> np.ndarray:
        """The body's offsets scaled so that its mesh is `height_m` tall (soles to crown), then
        per-segment scales (names from `models.skeleton.SEGMENTS`)."""
        return scale_segments(self.rest_offsets * (height_m / self.mesh_height), segment_scales)

    def rest_vertices_np(self, offsets: np.ndarray) -> np.ndarray:
        """The rest (T-pose) mesh (V, 3) fitted to offsets (22, 3); see the module docstring."""
        own, new = self.rest_joints, rest_positions(np.asarray(offsets, dtype=np.float64))
        s = float(head_ankle_span(new) / head_ankle_span(own))
        return s * self.rest_vertices + self._shape_matrix @ (new - s * own)

    def pose_np(
        self, rot: np.ndarray, root: np.ndarray, offsets: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """One pose skinned: local rotations (22, 3, 3), root (3,), offsets (22, 3) ->
        vertices (V, 3) and joint positions (22, 3)."""
        pos, grot = posing.fk(rot, np.asarray(root, dtype=np.float64), offsets)
        rest = self.rest_vertices_np(offsets)
        return posing.skin(self.dense_weights, rest, grot, pos, offsets), pos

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


def foot_vertex_ids(body: BodyMesh) -> list[np.ndarray]:
    """The vertices of each foot (left, right): ankle + toe skin weight > 0.5."""
    w = body.dense_weights
    return [
        np.flatnonzero(w[:, JOINT_INDEX[f"{s}_ankle"]] + w[:, JOINT_INDEX[f"{s}_foot"]] > 0.5)
        for s in SIDES
    ]


@lru_cache(maxsize=2)
def load_body_mesh(body_dir: Path) -> BodyMesh:
    """Shared BodyMesh for a body folder (pass `get_settings().body_dir`)."""
    return BodyMesh.load(body_dir)
