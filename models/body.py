"""Skinned body model (stands in for SMPL): the CC0 MakeHuman base mesh on our 22-joint skeleton.

Source data (`body_dir`, see shared/data/README.md): `3dobjs/base.obj` (MakeHuman "hm08" base
mesh), `rigs/standard/rig.cmu_mb.json` (31 CMU "mb" bones) and `weights.cmu_mb.json`.

Coordinates. The OBJ is +Y up, faces +Z, has its left at +X and is in decimeters, so the only
conversion is a scale by 0.1; vertices are stored pelvis-relative and `rest_root_translation`
stands the rest body on y = 0. The rig JSON's `default_position`s are in Blender's Z-up frame
and belong to a different (MakeHuman default) shape, so they are not used: joints are placed
as MPFB does it, at the centre of the mesh's joint cube named by the bone (strategy "CUBE") or
at the mean of the listed vertices ("MEAN"), then mirror-averaged (the mesh is exactly
symmetric). Only the 13,380 "body" vertices are kept (helper geometry and joint cubes are not).

Rest pose. The base mesh stands in an A-pose. Our rest pose is the T-pose of `models.skeleton`
(every global rotation the identity). The mesh is posed into it by linear blend skinning with
its own weights: the thighs and shins swing to straight down (-Y) and the upper arms and
forearms to horizontal (+-X), each by the minimal rotation; the feet keep their world
orientation (flat on the floor) and the hands follow the forearms. The pelvis, spine, neck,
head and collars keep the base mesh's natural posture (straightening the spine curve or the
forward-leaning neck by LBS would tilt the head and distort the torso). The body's own rest
offsets are the bone vectors of that T-pose.

Weights. Each rig bone's weights go to the joint of ours whose rotation follows that bone's
frame (the rotation-source column of `models.retarget.MB_JOINTS`), see `BONE_TO_JOINT`; then at most
four influences per vertex are kept and renormalized.

Shape. `BodyModel.rest_vertices_for(offsets)` fits the rest mesh to any subject's skeleton: the
mesh is scaled uniformly by the ratio s of the subjects' head-to-ankle spans (so head, hands and
feet keep their proportions), then each vertex moves by the weight-blended displacement of its
joints' rest positions (P'_j - s P_j). For a vertex bound to a joint with one bone below it,
the displacement is interpolated along that bone (by the vertex' projection on it), so limbs
and the torso stretch smoothly instead of shifting rigidly. For the body's own offsets the
mesh is unchanged. `offsets_for_height(h)` scales the body's offsets so that its mesh is h tall
(soles to crown); `models.skeleton.scale_offsets` targets the leg-based `standing_height`, which
for this body is 4 cm below the mesh height.

Boxes. Lower body = vertices whose strongest joint is the pelvis or a leg joint, boxed in an
upright frame with the pelvis' yaw; upper body = the rest (spine, arms, head), boxed in
spine3's global frame. Both are tight min/max boxes.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cached_property, lru_cache
from pathlib import Path

import numpy as np
import torch

from models.kinematics import facing_yaw, fk
from models.retarget import MB_JOINTS, swing_rotation
from models.rotations import sixd_to_matrix, yaw_matrix
from models.skeleton import (
    JOINT_INDEX,
    JOINT_NAMES,
    MIRROR,
    NUM_JOINTS,
    PARENTS,
    canonical_directions,
    children,
    scale_segments,
)

OBJ_UNIT_M = 0.1  # MakeHuman base-mesh unit: decimeter
MAX_INFLUENCES = 4

# Rig bone -> our joint whose frame the bone's vertices follow.
BONE_TO_JOINT: dict[str, str] = {
    "Hips": "pelvis",
    "LHipJoint": "pelvis",
    "RHipJoint": "pelvis",
    "LeftUpLeg": "left_hip",
    "RightUpLeg": "right_hip",
    "LeftLeg": "left_knee",
    "RightLeg": "right_knee",
    "LeftFoot": "left_ankle",
    "RightFoot": "right_ankle",
    "LeftToeBase": "left_foot",
    "RightToeBase": "right_foot",
    "LowerBack": "spine1",
    "Spine": "spine2",
    "Spine1": "spine3",
    "Neck": "neck",
    "Neck1": "head",  # turns about Neck1's head, where our head joint sits
    "Head": "head",
    "LeftShoulder": "left_collar",
    "RightShoulder": "right_collar",
    "LeftArm": "left_shoulder",
    "RightArm": "right_shoulder",
    "LeftForeArm": "left_elbow",
    "RightForeArm": "right_elbow",
    "LeftHand": "left_wrist",
    "RightHand": "right_wrist",
    "LeftFingerBase": "left_wrist",
    "RightFingerBase": "right_wrist",
    "LeftHandFinger1": "left_wrist",
    "RightHandFinger1": "right_wrist",
    "LThumb": "left_wrist",
    "RThumb": "right_wrist",
}

# Joints whose bone is swung onto the canonical direction when posing the A-pose mesh into our
# T-pose (the rotation applies to the joint's own bone, i.e. to the vertices it carries).
_SWUNG = ("left_hip", "right_hip", "left_knee", "right_knee",
          "left_shoulder", "right_shoulder", "left_elbow", "right_elbow")  # fmt: skip
# Joints whose vertices keep the parent's A-to-T rotation (the hands follow the forearms).
_FOLLOW_PARENT = ("left_wrist", "right_wrist")

# Vertices dominated by these joints form the lower-body box; the rest the upper-body box.
LOWER_JOINTS = ("pelvis", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle",
                "right_ankle", "left_foot", "right_foot")  # fmt: skip
BOX_NAMES = ("upper", "lower")
UPPER, LOWER = 0, 1


# ----------------------------------------------------------------------------- loading


def _read_obj(path: Path) -> tuple[np.ndarray, list[tuple[str, list[int]]]]:
    """Vertices (N, 3) and faces as (group, 0-based vertex indices) of an OBJ file."""
    verts: list[list[float]] = []
    faces: list[tuple[str, list[int]]] = []
    group = ""
    with path.open() as fh:
        for line in fh:
            if line.startswith("v "):
                verts.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("f "):
                faces.append((group, [int(t.split("/")[0]) - 1 for t in line.split()[1:]]))
            elif line.startswith("g "):
                group = line.split(maxsplit=1)[1].strip()
    return np.asarray(verts, dtype=np.float64), faces


def _ranges(spans: list[list[int]]) -> np.ndarray:
    """Inclusive [start, end] ranges -> sorted index array."""
    return np.concatenate([np.arange(a, b + 1) for a, b in spans])


def _bone_end(end: dict, verts: np.ndarray, groups: dict) -> np.ndarray:
    """Position of a bone head / tail on this mesh, as MPFB places it."""
    if end["strategy"] == "CUBE":
        return verts[_ranges(groups[end["cube_name"]])].mean(axis=0)
    if end["strategy"] == "MEAN":
        return verts[np.asarray(end["vertex_indices"])].mean(axis=0)
    raise ValueError(f"unsupported joint strategy {end['strategy']!r}")


def _symmetrize(pos: np.ndarray) -> np.ndarray:
    """Average joint positions (22, 3) with their mirror images (the mesh is symmetric)."""
    mirrored = pos[list(MIRROR)] * np.array([-1.0, 1.0, 1.0])
    return 0.5 * (pos + mirrored)


def _transfer_weights(
    weights: dict[str, list[list[float]]], keep: np.ndarray, n_total: int
) -> tuple[np.ndarray, np.ndarray]:
    """Rig bone weights -> (V, 4) joint indices and normalized weights for the kept vertices."""
    dense = np.zeros((n_total, NUM_JOINTS))
    for bone, pairs in weights.items():
        if bone not in BONE_TO_JOINT:
            raise ValueError(f"weights name bone {bone!r}, which has no joint mapping")
        arr = np.asarray(pairs, dtype=np.float64)
        np.add.at(dense[:, JOINT_INDEX[BONE_TO_JOINT[bone]]], arr[:, 0].astype(np.int64), arr[:, 1])
    dense = dense[keep]
    idx = np.argsort(-dense, axis=1, kind="stable")[:, :MAX_INFLUENCES]
    w = np.take_along_axis(dense, idx, axis=1)
    total = w.sum(axis=1, keepdims=True)
    if np.any(total <= 0):
        raise ValueError("some body vertices carry no skin weight")
    w = w / total
    idx = np.where(w > 0, idx, idx[:, :1])  # unused slots point at the main joint, weight 0
    return idx.astype(np.int64), w


def _segment_child() -> list[int]:
    """For each joint, the child along whose bone its vertices' shape displacement is
    interpolated (-1: the joint's displacement is applied rigidly)."""
    kids = children()
    out = [k[0] if len(k) == 1 else -1 for k in kids]
    out[JOINT_INDEX["spine3"]] = JOINT_INDEX["neck"]
    return out


@dataclass(frozen=True)
class BodyData:
    """The parsed body in our rest pose (T-pose), meters, pelvis at the origin."""

    rest_vertices: np.ndarray  # (V, 3)
    faces: np.ndarray  # (T, 3) int64 triangles
    rest_joints: np.ndarray  # (22, 3)
    rest_offsets: np.ndarray  # (22, 3)
    pelvis_height: float  # rest pelvis height above the soles (floor)
    joint_indices: np.ndarray  # (V, 4) int64
    vertex_weights: np.ndarray  # (V, 4), rows sum to 1
    source_vertex_ids: np.ndarray  # (V,) index of each vertex in base.obj


def parse_body(body_dir: Path) -> BodyData:
    """Parse the body files and pose the mesh into our T-pose (see the module docstring)."""
    verts, obj_faces = _read_obj(body_dir / "3dobjs" / "base.obj")
    verts = verts * OBJ_UNIT_M
    rig = json.loads((body_dir / "rigs" / "standard" / "rig.cmu_mb.json").read_text())
    weights_path = body_dir / "rigs" / "standard" / "weights.cmu_mb.json"
    weights = json.loads(weights_path.read_text())["weights"]
    groups_path = body_dir / "mesh_metadata" / "basemesh_vertex_groups.json"
    groups = json.loads(groups_path.read_text())

    excluded = np.zeros(len(verts), dtype=bool)
    excluded[_ranges(groups["HelperGeometry"])] = True
    excluded[_ranges(groups["JointCubes"])] = True
    keep = np.flatnonzero(~excluded)
    new_id = np.full(len(verts), -1, dtype=np.int64)
    new_id[keep] = np.arange(len(keep))
    tris: list[list[int]] = []
    for _, face in obj_faces:
        ids = new_id[face]
        if np.any(ids < 0):
            continue
        tris.extend([ids[0], ids[k], ids[k + 1]] for k in range(1, len(ids) - 1))
    faces = np.asarray(tris, dtype=np.int64)

    # Our joints at the rig bones' heads (position column of the mb mapping).
    apose_joints = np.stack(
        [_bone_end(rig[MB_JOINTS[n][0]]["head"], verts, groups) for n in JOINT_NAMES]
    )
    apose_joints = _symmetrize(apose_joints)
    joint_idx, joint_w = _transfer_weights(weights, keep, len(verts))
    apose = verts[keep]

    # A-pose -> T-pose global rotations D_j, then LBS.
    canon = canonical_directions()
    kids = children()
    d = np.tile(np.eye(3), (NUM_JOINTS, 1, 1))
    for j, name in enumerate(JOINT_NAMES):
        if name in _SWUNG:
            (c,) = kids[j]
            d[j] = swing_rotation(apose_joints[c] - apose_joints[j], canon[c])
        elif name in _FOLLOW_PARENT:
            d[j] = d[PARENTS[j]]
    offsets = np.zeros((NUM_JOINTS, 3))
    tpose_joints = np.zeros((NUM_JOINTS, 3))
    for j, p in enumerate(PARENTS):
        if p >= 0:
            offsets[j] = d[p] @ (apose_joints[j] - apose_joints[p])
            tpose_joints[j] = tpose_joints[p] + offsets[j]
    local = apose[:, None, :] - apose_joints[joint_idx]  # (V, 4, 3)
    moved = np.einsum("vkab,vkb->vka", d[joint_idx], local) + tpose_joints[joint_idx]
    rest = (joint_w[..., None] * moved).sum(axis=1)
    floor = float(rest[:, 1].min())
    return BodyData(
        rest_vertices=rest,
        faces=faces,
        rest_joints=tpose_joints,
        rest_offsets=offsets,
        pelvis_height=-floor,
        joint_indices=joint_idx,
        vertex_weights=joint_w,
        source_vertex_ids=keep,
    )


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


@dataclass(frozen=True)
class SurfaceSamples:
    """Fixed points on the mesh surface: face index and barycentric coordinates."""

    face_index: np.ndarray  # (n,) int64
    barycentric: np.ndarray  # (n, 3)


@dataclass(frozen=True)
class BodyBoxes:
    """Oriented boxes, index UPPER = 0 and LOWER = 1 along the second-to-last batch dim.

    A point x lies in box b when |R_b^T (x - center_b)| <= half_extents_b (per axis).
    """

    center: torch.Tensor  # (..., 2, 3)
    half_extents: torch.Tensor  # (..., 2, 3)
    rotation: torch.Tensor  # (..., 2, 3, 3), columns = box axes in world coordinates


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
        np.add.at(out, (np.arange(self.num_vertices)[:, None], self.joint_indices),
                  self.vertex_weights)  # fmt: skip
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
    ) -> torch.Tensor:
        """LBS from FK output: global rotations (..., 22, 3, 3), joint positions (..., 22, 3)
        and the rest offsets they were computed with."""
        rest_j = rest_positions_torch(offsets)  # (..., 22, 3)
        rest_v = self.rest_vertices_for(offsets, vertex_ids)  # (..., V, 3)
        trans = positions - (global_rot @ rest_j[..., None])[..., 0]  # (..., 22, 3)
        mats = torch.cat([global_rot, trans[..., None]], dim=-1)  # (..., 22, 3, 4)
        w = self.tensor("dense_weights", global_rot)  # (V, 22)
        if vertex_ids is not None:
            w = w[vertex_ids]
        blended = (w @ mats.flatten(-2)).unflatten(-1, (3, 4))  # (..., V, 3, 4)
        return (blended[..., :3] @ rest_v[..., None])[..., 0] + blended[..., 3]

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
        off = torch.as_tensor(self.rest_offsets if offsets is None else offsets,
                              dtype=rot.dtype, device=rot.device)  # fmt: skip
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
        ids, inverse = np.unique(self.faces[samples.face_index], return_inverse=True)
        verts = self.skin_from_globals(global_rot, positions, offsets, vertex_ids=ids)
        corners = torch.as_tensor(inverse.reshape(-1, 3), device=verts.device)
        return _barycentric(verts[..., corners, :], samples.barycentric)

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


# ----------------------------------------------------------------------------- boxes


def box_frames(global_rot: torch.Tensor) -> torch.Tensor:
    """(..., 2, 3, 3) box frames from global joint rotations (..., 22, 3, 3): upper = spine3's
    global frame, lower = upright with the pelvis' yaw (heading)."""
    upper = global_rot[..., JOINT_INDEX["spine3"], :, :]
    lower = yaw_matrix(facing_yaw(global_rot[..., JOINT_INDEX["pelvis"], :, :]))
    return torch.stack([upper, lower], dim=-3)


def fit_body_boxes(
    vertices: torch.Tensor, global_rot: torch.Tensor, lower_mask: np.ndarray
) -> BodyBoxes:
    """Tight min/max boxes of the upper (~lower_mask) and lower (lower_mask) vertices
    (..., V, 3), in the frames of `box_frames(global_rot)`."""
    frames = box_frames(global_rot)
    lower_idx = torch.as_tensor(np.flatnonzero(lower_mask), device=vertices.device)
    upper_idx = torch.as_tensor(np.flatnonzero(~lower_mask), device=vertices.device)
    centers, halves = [], []
    for b, idx in ((UPPER, upper_idx), (LOWER, lower_idx)):
        r = frames[..., b, :, :]
        local = vertices[..., idx, :] @ r  # row vectors: R^T x
        lo, hi = local.min(dim=-2).values, local.max(dim=-2).values
        centers.append((r @ (0.5 * (lo + hi))[..., None])[..., 0])
        halves.append(0.5 * (hi - lo))
    return BodyBoxes(torch.stack(centers, dim=-2), torch.stack(halves, dim=-2), frames)


def box_local(points: torch.Tensor, boxes: BodyBoxes) -> torch.Tensor:
    """Points (..., P, 3) in each box's frame, relative to its center: (..., P, 2, 3)."""
    rel = points[..., :, None, :] - boxes.center[..., None, :, :]
    return (boxes.rotation[..., None, :, :, :].transpose(-1, -2) @ rel[..., None])[..., 0]


def points_in_boxes(points: torch.Tensor, boxes: BodyBoxes, margin: float = 1e-6) -> torch.Tensor:
    """(..., P, 2) bool: point inside box (upper, lower), with a small tolerance."""
    local = box_local(points, boxes)
    return (local.abs() <= boxes.half_extents[..., None, :, :] + margin).all(dim=-1)


def box_signed_distance(points: torch.Tensor, boxes: BodyBoxes) -> torch.Tensor:
    """(..., P, 2) signed distance from each point to each box (negative inside)."""
    q = box_local(points, boxes).abs() - boxes.half_extents[..., None, :, :]
    outside = q.clamp(min=0.0).norm(dim=-1)
    inside = q.max(dim=-1).values.clamp(max=0.0)
    return outside + inside


def unit_box_points(n: int, seed: int = 0) -> np.ndarray:
    """(n, 3) seeded uniform points in [-1, 1]^3."""
    return np.random.default_rng(seed).uniform(-1.0, 1.0, size=(n, 3))


def unit_box_grid(per_axis: int) -> np.ndarray:
    """(per_axis^3, 3) cell-centred grid points in [-1, 1]^3."""
    t = (np.arange(per_axis) + 0.5) / per_axis * 2.0 - 1.0
    return np.stack(np.meshgrid(t, t, t, indexing="ij"), axis=-1).reshape(-1, 3)


def box_points(boxes: BodyBoxes, unit: np.ndarray | torch.Tensor) -> torch.Tensor:
    """Map unit-cube points (P, 3) into each box: (..., 2, P, 3), differentiable w.r.t. the
    box parameters."""
    u = torch.as_tensor(unit, dtype=boxes.center.dtype, device=boxes.center.device)
    scaled = boxes.half_extents[..., None, :] * u  # (..., 2, P, 3)
    return boxes.center[..., None, :] + scaled @ boxes.rotation.transpose(-1, -2)


def sample_box_points(boxes: BodyBoxes, n: int, seed: int = 0) -> torch.Tensor:
    """(..., 2, n, 3) seeded uniform points inside each box (the same unit samples each call)."""
    return box_points(boxes, unit_box_points(n, seed))


# ----------------------------------------------------------------------------- figure


def _draw_mesh(
    ax, verts: np.ndarray, faces: np.ndarray, h: int, d: int, colors: np.ndarray
) -> None:
    """Painter's-algorithm drawing of a mesh projected on axes (h, y), viewed from +d."""
    from matplotlib.collections import PolyCollection

    tri = verts[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True) + 1e-12
    shade = 0.35 + 0.65 * np.clip(normal[:, d], 0.0, 1.0)
    order = np.argsort(tri[:, :, d].mean(axis=1))
    face_rgb = colors[faces].mean(axis=1) * shade[:, None]
    ax.add_collection(PolyCollection(tri[order][:, :, [h, 1]], facecolors=face_rgb[order],
                                     edgecolors="none"))  # fmt: skip


def plot_rest_body(body: BodyModel, path: Path) -> Path:
    """Front and side view PNG of the rest mesh standing on the floor (lower-body vertices
    blue, upper grey), with the 22 joints (red) and the two body boxes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    root = torch.as_tensor(body.rest_root_translation)
    eye = torch.eye(3, dtype=torch.float64).expand(NUM_JOINTS, 3, 3)
    verts, joints, _ = body.skin_with_joints(eye, root)
    boxes = body.boxes(eye, root)
    corners = box_points(boxes, unit_box_grid(2) * 2.0).numpy()  # (2, 8, 3) cube corners
    edges = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
    v, jp = verts.numpy(), joints.numpy()
    colors = np.where(body.lower_mask[:, None], [[0.55, 0.7, 0.95]], [[0.85, 0.85, 0.85]])
    fig, axes = plt.subplots(1, 2, figsize=(12, 7), width_ratios=[1.8, 1])
    views = ((0, 2, "front (view from +z; +x = body's left)"), (2, 0, "side (view from +x)"))
    for ax, (h, d, title) in zip(axes, views, strict=True):
        _draw_mesh(ax, v, body.faces, h, d, colors)
        ax.scatter(jp[:, h], jp[:, 1], s=16, c="red", zorder=3)
        for b, color in ((UPPER, "tab:orange"), (LOWER, "tab:green")):
            for a, c in edges:
                ax.plot(corners[b, [a, c], h], corners[b, [a, c], 1], color=color, lw=1, zorder=4)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_xlim(v[:, h].min() - 0.05, v[:, h].max() + 0.05)
        ax.set_ylim(-0.05, v[:, 1].max() + 0.05)
        ax.set_aspect("equal")
        ax.set_title(title)
        ax.set_xlabel("x (m)" if h == 0 else "z (m)")
        ax.set_ylabel("y (m)")
    fig.suptitle(f"body rest pose: {body.mesh_height:.3f} m tall, {body.num_vertices} vertices; "
                 "boxes: upper (orange), lower (green)")  # fmt: skip
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
