"""The default start pose: a relaxed standing pose taken from the captured data.

`compute_start_pose` picks, among the first frames of training windows whose root barely moves
(< 0.1 m/s over the next 10 frames), the medoid of the pelvis-relative joint positions, and
stores its local 6D rotations (root canonicalized to face +Z) and its root height as a
fraction of the subject's leg length (thigh + shin), so it can be put on any body.
`goalmotion train start-pose` writes it to models/checkpoints/start_pose.json.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from models.settings import PROJECT_ROOT
from models.skeleton import JOINT_INDEX

if TYPE_CHECKING:
    from models.data.build import MotionData

# models.training.CHECKPOINT_DIR (this module is read by the torch-free API: no import of it)
START_POSE_PATH = PROJECT_ROOT / "models" / "checkpoints" / "start_pose.json"


def leg_length(offsets: np.ndarray) -> float:
    o = np.asarray(offsets)
    return float(
        np.linalg.norm(o[JOINT_INDEX["right_knee"]]) + np.linalg.norm(o[JOINT_INDEX["right_ankle"]])
    )


def compute_start_pose(data: MotionData) -> dict:
    import torch

    from models.data.windows import WindowSampler

    sampler = WindowSampler(data, "train", mirror_prob=0.0)
    b = sampler.batch(np.arange(len(sampler)))
    speed = (b["root"][:, 10] - b["root"][:, 0]).norm(dim=-1) * 3.0  # m/s over 1/3 s
    still = torch.where(speed < 0.1)[0]
    rel = b["positions"][still, 0] - b["positions"][still, 0, :1]  # (S, 22, 3)
    d = (rel[:, None] - rel[None]).norm(dim=-1).mean(-1)  # (S, S)
    pick = int(still[int(d.sum(1).argmin())])
    offsets = b["offsets"][pick].numpy()
    return {
        "rotations_6d": b["rot6d"][pick, 0].tolist(),
        "root_height_over_leg": float(b["root"][pick, 0, 1]) / leg_length(offsets),
        "source": {
            "clip": data.clips[int(sampler.index[pick, 0])]["name"],
            "frame": int(sampler.index[pick, 1]),
            "candidates": len(still),
        },
    }


def load_start_pose(path: Path = START_POSE_PATH) -> dict:
    return json.loads(Path(path).read_text())
