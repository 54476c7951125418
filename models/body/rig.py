"""The body's source files parsed into our T-pose: OBJ reading, joint placement, the A-to-T
posing and the rig-weight transfer onto our 22 joints (`parse_body` -> `BodyData`).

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
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import zipfile
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from models import retarget, skeleton
from models.retarget import MB_JOINTS, swing_rotation
from models.skeleton import (
    JOINT_INDEX,
    JOINT_NAMES,
    MIRROR,
    NUM_JOINTS,
    PARENTS,
    canonical_directions,
    children,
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
_SWUNG = (
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
)
# Joints whose vertices keep the parent's A-to-T rotation (the hands follow the forearms).
_FOLLOW_PARENT = ("left_wrist", "right_wrist")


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


def _fan_triangles(obj_faces: list[tuple[str, list[int]]], new_id: np.ndarray) -> np.ndarray:
    """(T, 3) triangles (fans 0-k-k+1, in face order) of the faces whose vertices all stay
    (`new_id` >= 0), renumbered."""
    lens = np.fromiter((len(f) for _, f in obj_faces), dtype=np.int64, count=len(obj_faces))
    ids = new_id[np.fromiter((v for _, f in obj_faces for v in f), dtype=np.int64)]
    start = np.r_[0, np.cumsum(lens)[:-1]]
    kept = np.add.reduceat((ids < 0).astype(np.int64), start) == 0
    n_tri = lens - 2
    face = np.repeat(np.arange(len(lens)), n_tri)
    k = np.arange(len(face)) - np.repeat(np.cumsum(n_tri) - n_tri, n_tri) + 1
    first = start[face]
    tris = np.stack([ids[first], ids[first + k], ids[first + k + 1]], axis=1)
    return tris[kept[face]].astype(np.int64)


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


SOURCES = (
    "3dobjs/base.obj",
    "rigs/standard/rig.cmu_mb.json",
    "rigs/standard/weights.cmu_mb.json",
    "mesh_metadata/basemesh_vertex_groups.json",
)


def load_body_data(body_dir: Path, cache_dir: Path | None = None) -> BodyData:
    """`parse_body`, its result kept in `cache_dir` (an npz named by the sha256 of the source
    files and of the code that parses them, so either changing makes a new one): a process
    start reads it in ~20 ms instead of parsing for ~0.35 s. A damaged file is parsed again."""
    if cache_dir is None:
        return parse_body(body_dir)
    h = hashlib.sha256()
    for rel in SOURCES:
        h.update((body_dir / rel).read_bytes())
    for module in (__file__, retarget.__file__, skeleton.__file__):
        h.update(Path(module).read_bytes())
    path = cache_dir / f"body-{h.hexdigest()[:16]}.npz"
    try:
        with np.load(path) as z:
            fields = {k: z[k] for k in z.files}
        return BodyData(**{**fields, "pelvis_height": float(fields["pelvis_height"])})
    except (OSError, ValueError, KeyError, TypeError, zipfile.BadZipFile):
        pass
    data = parse_body(body_dir)
    cache_dir.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=cache_dir, suffix=".npz")
    with os.fdopen(fd, "wb") as f:
        np.savez(f, **asdict(data))
    os.replace(tmp, path)  # atomic: concurrent processes each publish a complete file
    return data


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
    faces = _fan_triangles(obj_faces, new_id)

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
