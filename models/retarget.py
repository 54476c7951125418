"""Retarget the CMU BVH skeletons (cgspeed `mb` 31 joints, cgspeed `daz` 43 joints, raw
amc2bvh 31 joints) onto our 22-joint skeleton.

Each of our joints takes its position from one source joint (or a source End Site) and its
global orientation from one source joint chosen so that all of its children are rigid in that
frame. Zero-offset helper joints are folded into their neighbours: where a helper carries a
real rotation (mb's LowerBack and Neck), our joint sits at the helper's position with the
helper's rotation (so spine1 coincides with the pelvis and neck with spine3 in mb clips),
which keeps forward kinematics exact instead of smearing the helper's rotation over the
neighbouring bones.

Rest pose: the source's reference pose (its T-pose frame, or the ASF zero pose for raw
files) is mapped onto our canonical T-pose by one rotation Q_j per joint (built from the
reference's left-right and up axes for the branching joints (pelvis, spine3), the minimal swing
from the parent for chains). Our global rotation is then
    G_j(t) = R_src(t) R_src(ref)^T Q_j,
and our rest offsets are Q_parent^T (P_j(ref) - P_parent(ref)), so FK of the result
reproduces the source joint positions exactly and equal local rotations mean the same pose
on every source skeleton.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from models.bvh import BvhClip
from models.skeleton import JOINT_NAMES, NUM_JOINTS, PARENTS, canonical_directions, children

# our joint -> (position source, rotation source); "X@end" is X's End Site.
MB_JOINTS = {
    "pelvis": ("Hips", "Hips"),
    "left_hip": ("LeftUpLeg", "LeftUpLeg"),
    "right_hip": ("RightUpLeg", "RightUpLeg"),
    "spine1": ("LowerBack", "LowerBack"),
    "left_knee": ("LeftLeg", "LeftLeg"),
    "right_knee": ("RightLeg", "RightLeg"),
    "spine2": ("Spine", "Spine"),
    "left_ankle": ("LeftFoot", "LeftFoot"),
    "right_ankle": ("RightFoot", "RightFoot"),
    "spine3": ("Spine1", "Spine1"),
    "left_foot": ("LeftToeBase", "LeftToeBase"),
    "right_foot": ("RightToeBase", "RightToeBase"),
    "neck": ("Neck", "Neck"),
    "left_collar": ("LeftShoulder", "LeftShoulder"),
    "right_collar": ("RightShoulder", "RightShoulder"),
    "head": ("Neck1", "Head"),
    "left_shoulder": ("LeftArm", "LeftArm"),
    "right_shoulder": ("RightArm", "RightArm"),
    "left_elbow": ("LeftForeArm", "LeftForeArm"),
    "right_elbow": ("RightForeArm", "RightForeArm"),
    "left_wrist": ("LeftHand", "LeftHand"),
    "right_wrist": ("RightHand", "RightHand"),
}
# Raw amc2bvh output uses the ASF bone names; same hierarchy as mb.
_ASF_NAMES = {
    "Hips": "hip",
    "LeftUpLeg": "lfemur",
    "RightUpLeg": "rfemur",
    "LowerBack": "lowerback",
    "LeftLeg": "ltibia",
    "RightLeg": "rtibia",
    "Spine": "upperback",
    "LeftFoot": "lfoot",
    "RightFoot": "rfoot",
    "Spine1": "thorax",
    "LeftToeBase": "ltoes",
    "RightToeBase": "rtoes",
    "Neck": "lowerneck",
    "LeftShoulder": "lclavicle",
    "RightShoulder": "rclavicle",
    "Neck1": "upperneck",
    "Head": "head",
    "LeftArm": "lhumerus",
    "RightArm": "rhumerus",
    "LeftForeArm": "lradius",
    "RightForeArm": "rradius",
    "LeftHand": "lwrist",
    "RightHand": "rwrist",
}
_ASF = {k: (_ASF_NAMES[p], _ASF_NAMES[r]) for k, (p, r) in MB_JOINTS.items()}
_DAZ = {
    "pelvis": ("hip", "hip"),
    "left_hip": ("lThigh", "lThigh"),
    "right_hip": ("rThigh", "rThigh"),
    "spine1": ("hip", "hip"),
    "left_knee": ("lShin", "lShin"),
    "right_knee": ("rShin", "rShin"),
    "spine2": ("abdomen", "abdomen"),
    "left_ankle": ("lFoot", "lFoot"),
    "right_ankle": ("rFoot", "rFoot"),
    "spine3": ("chest", "chest"),
    "left_foot": ("lFoot@end", "lFoot"),
    "right_foot": ("rFoot@end", "rFoot"),
    "neck": ("neck", "neck"),
    "left_collar": ("lCollar", "lCollar"),
    "right_collar": ("rCollar", "rCollar"),
    "head": ("head", "head"),
    "left_shoulder": ("lShldr", "lShldr"),
    "right_shoulder": ("rShldr", "rShldr"),
    "left_elbow": ("lForeArm", "lForeArm"),
    "right_elbow": ("rForeArm", "rForeArm"),
    "left_wrist": ("lHand", "lHand"),
    "right_wrist": ("rHand", "rHand"),
}

CMU_UNIT_M = 2.54 / 45.0  # ASF length unit: (1 / 0.45) inch
SKELETONS = {
    # kind: (mapping, meters per file unit, frame 0 is a converter-added T-pose)
    "mb": (MB_JOINTS, CMU_UNIT_M, True),
    "daz": (_DAZ, 0.01, True),
    "asf": (_ASF, CMU_UNIT_M, False),
}


def detect_kind(clip: BvhClip) -> str:
    names = set(clip.names)
    if {"Hips", "LeftUpLeg", "LowerBack"} <= names:
        return "mb"
    if {"hip", "abdomen", "lThigh"} <= names:
        return "daz"
    if {"hip", "lfemur", "lowerback"} <= names:
        return "asf"
    raise ValueError("unknown BVH skeleton (expected CMU mb, daz or raw ASF joint names)")


@dataclass
class Retargeted:
    """A clip on our skeleton, at the source frame rate, T-pose frame removed."""

    offsets: np.ndarray  # (22, 3) rest offsets, meters
    local_rot: np.ndarray  # (F, 22, 3, 3)
    root_translation: np.ndarray  # (F, 3), meters
    positions: np.ndarray  # (F, 22, 3), meters: the source joints' positions
    kind: str


def _positions(clip: BvhClip, mapping: dict, glob_r: np.ndarray, glob_p: np.ndarray) -> np.ndarray:
    out = np.empty((glob_p.shape[0], NUM_JOINTS, 3))
    for j, name in enumerate(JOINT_NAMES):
        src = mapping[name][0]
        if src.endswith("@end"):
            k = clip.index(src[:-4])
            end = clip.joints[k].end_site
            if end is None:
                raise ValueError(f"{src[:-4]} has no End Site")
            out[:, j] = glob_p[:, k] + glob_r[:, k] @ end
        else:
            out[:, j] = glob_p[:, clip.index(src)]
    return out


def swing_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Minimal rotation taking direction a onto direction b."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(a @ b)
    if c < -0.999999:
        axis = np.cross(a, [1.0, 0, 0]) if abs(a[0]) < 0.9 else np.cross(a, [0, 1.0, 0])
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


# Branching joints get their rest frame from two reference directions: left-right (from a
# left/right descendant pair) and up (towards a descendant above). Bone-vector fits are not
# used there: the hips of one figure sit above the pelvis joint and of another below it.
_FRAME_AXES = {
    "pelvis": ("left_hip", "right_hip", "spine3"),
    "spine3": ("left_shoulder", "right_shoulder", "head"),
}


def _frame(lateral: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Rotation whose columns are +X along `lateral`, +Y along `up` (orthogonalized), +Z."""
    x = lateral / np.linalg.norm(lateral)
    y = up - (up @ x) * x
    y /= np.linalg.norm(y)
    return np.stack([x, y, np.cross(x, y)], axis=1)


def rest_alignment(ref_pos: np.ndarray) -> np.ndarray:
    """Q_j (22, 3, 3) mapping our canonical T-pose frame onto the reference pose's frame."""
    canon = canonical_directions()
    kids = children()
    q = np.empty((NUM_JOINTS, 3, 3))
    for j, name in enumerate(JOINT_NAMES):
        qp = q[PARENTS[j]] if PARENTS[j] >= 0 else np.eye(3)
        vecs = [(c, ref_pos[c] - ref_pos[j]) for c in kids[j]]
        vecs = [(c, v) for c, v in vecs if np.linalg.norm(v) > 1e-6]
        if name in _FRAME_AXES:
            left, right, up = (JOINT_NAMES.index(n) for n in _FRAME_AXES[name])
            q[j] = _frame(ref_pos[left] - ref_pos[right], ref_pos[up] - ref_pos[j])
        elif len(vecs) == 1:
            c, v = vecs[0]
            q[j] = swing_rotation(qp @ canon[c], v) @ qp
        else:
            q[j] = qp
    return q


def retarget(clip: BvhClip, kind: str | None = None) -> Retargeted:
    kind = kind or detect_kind(clip)
    mapping, unit, has_tpose = SKELETONS[kind]
    glob_r, glob_p = clip.global_transforms()
    glob_p = glob_p * unit
    if has_tpose:
        ref_r, ref_p = glob_r[:1], glob_p[:1]
        glob_r, glob_p = glob_r[1:], glob_p[1:]
    else:
        zero = BvhClip(clip.joints, clip.frame_time, np.zeros((1, clip.motion.shape[1])))
        ref_r, ref_p = zero.global_transforms()
        ref_p = ref_p * unit
    scaled = _scaled_end_sites(clip, unit)
    pos = _positions(scaled, mapping, glob_r, glob_p)
    ref_pos = _positions(scaled, mapping, ref_r, ref_p)[0]
    q = rest_alignment(ref_pos)
    rot_idx = [clip.index(mapping[n][1]) for n in JOINT_NAMES]
    g = glob_r[:, rot_idx] @ ref_r[0, rot_idx].transpose(0, 2, 1) @ q  # (F, 22, 3, 3)
    local = g.copy()
    offsets = np.zeros((NUM_JOINTS, 3))
    for j, p in enumerate(PARENTS):
        if p >= 0:
            local[:, j] = g[:, p].transpose(0, 2, 1) @ g[:, j]
            offsets[j] = q[p].T @ (ref_pos[j] - ref_pos[p])
    return Retargeted(offsets, local, pos[:, 0].copy(), pos, kind)


def _scaled_end_sites(clip: BvhClip, unit: float) -> BvhClip:
    joints = []
    for jt in clip.joints:
        end = None if jt.end_site is None else jt.end_site * unit
        joints.append(type(jt)(jt.name, jt.parent, jt.offset, jt.channels, jt.channel_start, end))
    return BvhClip(joints, clip.frame_time, clip.motion)
