"""motion.json (the `models.request.Motion` shape, docs/motion-format.md) from a sampled
canonical motion: world positions and rotations, the key joints, the goals and the metrics on
the skinned body (`models.skinned_metrics`)."""

from __future__ import annotations

import numpy as np
import torch

from models.body import BodyModel
from models.environment import Environment, Frame
from models.kinematics import fk
from models.metrics import foot_skating_ratio
from models.request import FPS, JobRequest
from models.rotations import matrix_to_6d, sixd_to_matrix
from models.skeleton import JOINT_INDEX, JOINT_NAMES, PARENTS
from models.skinned_metrics import skinned_report

GOAL_WARN_M = 0.10  # a goal missed by more than this is reported
PENETRATION_WARN_M = 0.04  # so is a body deeper than this inside the scene


def warnings(goals: list, dists: list[float], rep: dict, task: str) -> list[str]:
    """What a person should know before using the motion: missed goals, a body inside the
    scene, feet off or below the floor (not for climb, whose feet are on holds)."""
    out = [
        f"goals[{i}] ({j} at frame {f}) is missed by {100 * d:.0f} cm"
        for i, ((j, f, _), d) in enumerate(zip(goals, dists, strict=True))
        if d > GOAL_WARN_M
    ]
    if rep["max_penetration_m"] > PENETRATION_WARN_M:
        out.append(
            f"the body goes {100 * rep['max_penetration_m']:.0f} cm into the scene at its "
            f"deepest ({100 * rep['collision_frame_ratio']:.0f} % of frames over 5 cm)"
        )
    if task != "climb" and not rep["grounded"]:
        out.append(
            f"the feet are off the floor in {100 * rep['unsupported_frame_ratio']:.0f} % of "
            f"frames, {100 * rep['below_floor_m']:.0f} cm below it at worst"
        )
    return out


def motion_json(
    env: Environment,
    frame: Frame,
    body: BodyModel,
    rot6d: torch.Tensor,
    root: torch.Tensor,
    offsets: torch.Tensor,
    kf: torch.Tensor,
    joints: tuple[str, ...],
    goals: list[tuple[str, int, np.ndarray]],
    req: JobRequest,
    index: int,
    versions: dict,
) -> dict:
    """One motion: rot6d (N, 22, 6) local and root (N, 3) canonical, kf (N, K, 9) Stage 1's
    key-joint features, goals (joint, frame, world position)."""
    rot = sixd_to_matrix(rot6d)
    pos_c, _ = fk(rot, root, offsets)
    pos_w = frame.to_world(pos_c.numpy().astype(np.float64))
    # world rotations: the root's global rotation turns by the frame's yaw
    ry = frame.rotation_torch(rot.dtype)
    rot_w = rot.clone()
    rot_w[:, 0] = ry @ rot[:, 0]
    root_w = frame.to_world(root.numpy().astype(np.float64))
    rep = skinned_report(env, frame, body, rot6d, root, offsets)
    dists = [float(np.linalg.norm(pos_w[f, JOINT_INDEX[j]] - p)) for j, f, p in goals]
    return {
        "fps": FPS,
        "joint_names": list(JOINT_NAMES),
        "parents": list(PARENTS),
        "frames": int(req.frames),
        "positions": pos_w.round(5).tolist(),
        "rotations_6d": matrix_to_6d(rot_w).numpy().round(6).tolist(),
        "root_translation": root_w.round(5).tolist(),
        "offsets": offsets.numpy().round(6).tolist(),
        "body": req.body.model_dump(),
        "goals": [{"joint": j, "position": p.tolist(), "frame": f} for j, f, p in goals],
        "key_joints": {
            j: frame.to_world(kf[:, i, :3].numpy().astype(np.float64)).round(5).tolist()
            for i, j in enumerate(joints)
        },
        "metrics": {
            "dist_to_goal_m": [round(d, 4) for d in dists],
            **rep.as_dict(),
            "foot_skating_ratio": round(foot_skating_ratio(pos_w, env.floor_y), 4),
            "warnings": warnings(goals, dists, rep.as_dict(), req.task),
        },
        "seed": int(req.seed),
        "sample": index,
        "task": req.task,
        "model_versions": versions,
    }
