"""Our 22-joint skeleton (SMPL / HumanML3D order), its rest pose and the body-shape vector.

Rest pose: every joint's global rotation is the identity and bones point along the canonical
T-pose directions below (character faces +Z, +Y up, its left is +X). Offsets (bone vectors in
the parent's rest frame) are per subject: their lengths are the body shape.
"""

from __future__ import annotations

import numpy as np

JOINT_NAMES: tuple[str, ...] = (
    "pelvis",
    "left_hip",
    "right_hip",
    "spine1",
    "left_knee",
    "right_knee",
    "spine2",
    "left_ankle",
    "right_ankle",
    "spine3",
    "left_foot",
    "right_foot",
    "neck",
    "left_collar",
    "right_collar",
    "head",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
)
PARENTS: tuple[int, ...] = (
    -1,
    0,
    0,
    0,
    1,
    2,
    3,
    4,
    5,
    6,
    7,
    8,
    9,
    9,
    9,
    12,
    13,
    14,
    16,
    17,
    18,
    19,
)
NUM_JOINTS = len(JOINT_NAMES)
JOINT_INDEX = {n: i for i, n in enumerate(JOINT_NAMES)}

# Left/right counterpart of each joint (for mirroring).
MIRROR: tuple[int, ...] = tuple(
    JOINT_INDEX[n.replace("left_", "#").replace("right_", "left_").replace("#", "right_")]
    for n in JOINT_NAMES
)

FEET = (
    JOINT_INDEX["left_ankle"],
    JOINT_INDEX["right_ankle"],
    JOINT_INDEX["left_foot"],
    JOINT_INDEX["right_foot"],
)
# height of each foot joint (FEET order) above the sole of a planted foot, for the default
# 1.70 m body (the pipeline measures it on the skinned mesh of each request)
FLOOR_CLEARANCE_M = (0.075, 0.08, 0.02, 0.025)

# the four limb ends a climber holds on with (the climb task's key joints, its holds' order)
LIMBS = ("left_wrist", "right_wrist", "left_foot", "right_foot")
LIMB_IDS = tuple(JOINT_INDEX[j] for j in LIMBS)

# Canonical rest direction of the bone parent -> joint (unit vectors, T-pose, facing +Z).
_CANON = {
    "left_hip": (1.0, -1.0, 0.3),
    "spine1": (0.0, 1.0, 0.0),
    "left_knee": (0.0, -1.0, 0.0),
    "spine2": (0.0, 1.0, 0.0),
    "left_ankle": (0.0, -1.0, 0.0),
    "spine3": (0.0, 1.0, 0.0),
    "left_foot": (0.0, -0.3, 1.0),
    "neck": (0.0, 1.0, 0.0),
    "left_collar": (1.0, 0.3, 0.0),
    "head": (0.0, 1.0, 0.0),
    "left_shoulder": (1.0, 0.0, 0.0),
    "left_elbow": (1.0, 0.0, 0.0),
    "left_wrist": (1.0, 0.0, 0.0),
}


def canonical_directions() -> np.ndarray:
    """(22, 3) unit rest direction of each joint's incoming bone (pelvis: zero)."""
    out = np.zeros((NUM_JOINTS, 3))
    for name, d in _CANON.items():
        v = np.asarray(d) / np.linalg.norm(d)
        out[JOINT_INDEX[name]] = v
        if name.startswith("left_"):
            out[JOINT_INDEX["right_" + name[5:]]] = v * np.array([-1.0, 1.0, 1.0])
    return out


def children(parents: tuple[int, ...] = PARENTS) -> list[list[int]]:
    kids: list[list[int]] = [[] for _ in parents]
    for j, p in enumerate(parents):
        if p >= 0:
            kids[p].append(j)
    return kids


def rest_positions(offsets: np.ndarray) -> np.ndarray:
    """Rest-pose joint positions (..., 22, 3) from offsets (..., 22, 3), pelvis at the origin."""
    pos = np.zeros_like(offsets)
    for j, p in enumerate(PARENTS):
        if p >= 0:
            pos[..., j, :] = pos[..., p, :] + offsets[..., j, :]
    return pos


def bone_lengths(offsets: np.ndarray) -> np.ndarray:
    return np.linalg.norm(offsets, axis=-1)


# Standing height from the skeleton. The CMU skeletons' torsos are short (the ASF thorax /
# neck bones are fitted to marker clusters, not to anatomy), so height comes from the legs:
# thigh (hip -> knee) = 0.245 H and shank (knee -> ankle) = 0.246 H (Drillis & Contini 1966
# segment proportions, as tabulated in Winter, Biomechanics and Motor Control of Human
# Movement, Fig. 4.1).
LEG_FRACTION_OF_HEIGHT = 0.245 + 0.246


def standing_height(offsets: np.ndarray) -> np.ndarray:
    """Standing height (m) of a subject estimated from its rest offsets (..., 22, 3)."""
    lengths = bone_lengths(offsets)
    legs = [JOINT_INDEX[n] for n in ("left_knee", "right_knee", "left_ankle", "right_ankle")]
    return lengths[..., legs].sum(axis=-1) / 2.0 / LEG_FRACTION_OF_HEIGHT


# Segments whose lengths summarize a body (the API's optional per-segment scales use these).
SEGMENTS: dict[str, tuple[str, ...]] = {
    "thigh": ("left_knee", "right_knee"),
    "shin": ("left_ankle", "right_ankle"),
    "foot": ("left_foot", "right_foot"),
    "torso": ("spine1", "spine2", "spine3", "neck"),
    "neck_head": ("head",),
    "shoulder": ("left_collar", "right_collar", "left_shoulder", "right_shoulder"),
    "upper_arm": ("left_elbow", "right_elbow"),
    "forearm": ("left_wrist", "right_wrist"),
    "hip_width": ("left_hip", "right_hip"),
}
SHAPE_DIM = 1 + len(SEGMENTS)


def shape_vector(offsets: np.ndarray) -> np.ndarray:
    """Body-shape vector (..., 10): standing height, then segment lengths / height."""
    lengths = bone_lengths(offsets)
    height = standing_height(offsets)
    parts = [height[..., None]]
    for names in SEGMENTS.values():
        idx = [JOINT_INDEX[n] for n in names]
        sides = 2 if any(n.startswith("left_") for n in names) else 1
        seg = lengths[..., idx].sum(axis=-1) / sides
        parts.append((seg / height)[..., None])
    return np.concatenate(parts, axis=-1)


def scale_offsets(
    offsets: np.ndarray, height_m: float, segment_scales: dict[str, float] | None = None
) -> np.ndarray:
    """Scale rest offsets to a target standing height, then apply optional per-segment scales."""
    return scale_segments(offsets * (height_m / float(standing_height(offsets))), segment_scales)


def scale_segments(offsets: np.ndarray, segment_scales: dict[str, float] | None) -> np.ndarray:
    """Multiply the offsets of named segments (keys of SEGMENTS) by their scale factors."""
    out = offsets.copy()
    for seg, s in (segment_scales or {}).items():
        if seg not in SEGMENTS:
            raise ValueError(f"unknown segment {seg!r}; known: {', '.join(SEGMENTS)}")
        for n in SEGMENTS[seg]:
            out[JOINT_INDEX[n]] *= s
    return out
