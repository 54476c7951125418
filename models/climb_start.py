"""The climb task's start pose: solved to put both hands and both feet on their frame-0 holds.

A climb request gives no start position: its four frame-0 goals are the start. The solve:
1. a library of captured holding poses (`compute_climb_poses`: every 5th frame of the training
   split's climbing takes at which all four limbs hold, `models.data.climb`, plus the default
   standing pose, each also mirrored), each put on the request's body;
2. per pose, the yaw about +Y and the translation that best align its four limb joints with the
   goals (least squares: Umeyama's closed form restricted to a rotation about one axis);
3. the best `TOP_K` by that residual refined by damped least-squares IK (`models.ik`) so the
   limbs land on the goals, and scored by the alignment residual (how far IK had to bend the
   captured pose) + `W_MISS` x the miss left + `W_PENETRATION` x the deepest penetration of the
   skinned body into the scene (points within `GRIP_RADIUS_M` of a goal excluded: the hand or
   foot on its hold);
   Before scoring, with a scene: `PUSH_ROUNDS` rounds of moving the pelvis out of the geometry
   (the mean SDF-gradient push of the skinned points inside it, grips excluded) and IK back
   onto the holds: the captured poses hung from jungle-gym bars, a wall needs the body in
   front of the holds;
4. the best one, or a refusal when even it misses a goal by more than `MAX_MISS_M` (the holds
   are farther apart than this body spans) or sits deeper than `MAX_PENETRATION_M` in the scene.

`goalmotion train climb-poses` writes the library to models/checkpoints/climb_poses.npz.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from models.ik import solve_ik
from models.kinematics import fk
from models.rotations import matrix_to_6d, sixd_to_matrix, yaw_matrix
from models.skeleton import LIMB_IDS, MIRROR
from models.training import CHECKPOINT_DIR

if TYPE_CHECKING:
    from models.data.build import MotionData

CLIMB_POSES_PATH = CHECKPOINT_DIR / "climb_poses.npz"
POSE_EVERY = 5
TOP_K = 12
IK_ITERS = 10
GRIP_RADIUS_M = 0.15
MAX_MISS_M = 0.10
MAX_PENETRATION_M = 0.10
W_PENETRATION = 2.0
W_MISS = 3.0
PUSH_ROUNDS = 6


def compute_climb_poses(data: MotionData, standing_rot6d: list) -> dict:
    """Local 6D rotations (P, 22, 6) of the holding poses, root yaw removed (facing +Z)."""
    from models.data.climb import climb_clips, limb_holds  # the dataset's code: training only

    rots, sources = [np.asarray(standing_rot6d, dtype=np.float32)[None]], ["standing"]
    for c in climb_clips(data, "train"):
        a = data.clip_arrays(c)
        holds = limb_holds(np.asarray(a["positions"]))
        frames = np.flatnonzero(holds.all(1))
        frames = frames[:: max(1, POSE_EVERY)]
        rots.append(np.asarray(a["rot6d"])[frames].astype(np.float32))
        sources += [f"{data.clips[c]['name']}:{int(f)}" for f in frames]
    rot6d = torch.from_numpy(np.concatenate(rots))
    m = sixd_to_matrix(rot6d)
    fwd = m[:, 0, :, 2]
    yaw = torch.atan2(fwd[:, 0], fwd[:, 2])
    m[:, 0] = yaw_matrix(-yaw) @ m[:, 0]
    flip = torch.diag(torch.tensor([-1.0, 1.0, 1.0]))
    m = torch.cat([m, (flip @ m @ flip)[:, list(MIRROR)]])  # each pose and its mirror image
    sources += [f"{s} mirrored" for s in sources]
    return {"rot6d": matrix_to_6d(m).numpy().astype(np.float32), "sources": sources}


def save_climb_poses(poses: dict, path: Path = CLIMB_POSES_PATH) -> Path:
    np.savez_compressed(path, rot6d=poses["rot6d"], sources=np.array(poses["sources"]))
    card = {"poses": len(poses["rot6d"]), "every": POSE_EVERY, "of": "training climbing takes"}
    path.with_suffix(".json").write_text(json.dumps(card, indent=1) + "\n")
    return path


def load_climb_poses(path: Path = CLIMB_POSES_PATH) -> torch.Tensor:
    with np.load(path) as z:
        return torch.from_numpy(z["rot6d"]).float()


@dataclass
class ClimbStart:
    rot6d: torch.Tensor  # (22, 6) local, the root's global (world yaw included)
    root: torch.Tensor  # (3,) world
    yaw: float  # the root's facing (radians, 0 = +Z)
    miss_m: np.ndarray  # (4,) each limb's distance from its goal
    penetration_m: float
    source: int  # library index


def align_yaw(points: torch.Tensor, goals: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per pose, the yaw and translation minimizing sum |R_y(yaw) p_i + t - g_i|^2.
    points (P, 4, 3), goals (4, 3) -> yaw (P,), t (P, 3)."""
    pc, gc = points.mean(1, keepdim=True), goals.mean(0, keepdim=True)
    a, b = points - pc, (goals - gc)[None]
    cos = (a[..., 0] * b[..., 0] + a[..., 2] * b[..., 2]).sum(-1)
    sin = (a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]).sum(-1)
    yaw = torch.atan2(sin, cos)
    t = gc - (yaw_matrix(yaw) @ pc.transpose(1, 2)).transpose(1, 2)
    return yaw, t[:, 0]


def solve_climb_start(
    library: torch.Tensor,
    offsets: torch.Tensor,
    goals: np.ndarray,
    penetration=None,
    push=None,
) -> ClimbStart:
    """goals (4, 3) world, LIMBS order; `penetration(rot6d, root) -> (P,)` the deepest
    penetration (m, >= 0) of each candidate's skinned body, grips excluded (None: not scored);
    `push(rot6d, root) -> (P, 3)` the root translation that moves each candidate's body out of
    the scene (None: no push): `PUSH_ROUNDS` rounds of push, then IK back onto the holds."""
    g = torch.as_tensor(goals, dtype=torch.float32)
    rot = sixd_to_matrix(library)
    pos, _ = fk(rot, torch.zeros(len(rot), 3), offsets)
    yaw, t = align_yaw(pos[:, list(LIMB_IDS)], g)
    fit = pos[:, list(LIMB_IDS)]
    fit = (yaw_matrix(yaw)[:, None] @ fit[..., None])[..., 0] + t[:, None]
    err = (fit - g).norm(dim=-1).mean(-1)
    pick = torch.argsort(err)[:TOP_K]
    rot = rot[pick].clone()
    rot[:, 0] = yaw_matrix(yaw[pick]) @ rot[:, 0]
    root = t[pick]
    target = g.expand(len(pick), 4, 3)
    rot = solve_ik(rot, root, offsets, list(LIMB_IDS), target, iters=IK_ITERS)
    for _ in range(PUSH_ROUNDS if push is not None else 0):
        moved = root + push(matrix_to_6d(rot), root)
        bent = solve_ik(rot, moved, offsets, list(LIMB_IDS), target, iters=IK_ITERS)
        bent = sixd_to_matrix(matrix_to_6d(bent))  # re-orthonormalized
        ok = torch.isfinite(bent).flatten(1).all(1)  # a diverged IK keeps the last round's
        rot = torch.where(ok[:, None, None, None], bent, rot)
        root = torch.where(ok[:, None], moved, root)
    pos, _ = fk(rot, root, offsets)
    miss = (pos[:, list(LIMB_IDS)] - g).norm(dim=-1)  # (K, 4)
    rot6d = matrix_to_6d(rot)
    pen = (
        penetration(rot6d, root)
        if penetration is not None
        else torch.zeros(len(pick), dtype=torch.float32)
    )
    score = err[pick] + W_MISS * miss.mean(-1) + W_PENETRATION * pen
    best = int(torch.argmin(score))
    fwd = rot[best, 0, :, 2]
    return ClimbStart(
        rot6d[best],
        root[best],
        float(math.atan2(float(fwd[0]), float(fwd[2]))),
        miss[best].numpy(),
        float(pen[best]),
        int(pick[best]),
    )
