"""Key-joint sets per task (shared/DESIGN.md) and the per-frame key-joint features:
global position (3) + global rotation in 6D (6) per key joint, K x 9 per frame.

Stage 2 is conditioned on the union of every task's key joints (`ALL_KEY_JOINTS`) with a mask,
so one full-body model serves every task.
"""

from __future__ import annotations

import torch

from models.kinematics import fk
from models.rotations import matrix_to_6d, sixd_to_matrix
from models.skeleton import JOINT_INDEX

FEATURES_PER_JOINT = 9


def joint_ids(names: tuple[str, ...]) -> list[int]:
    return [JOINT_INDEX[n] for n in names]


def key_joint_features(
    positions: torch.Tensor, global_rot: torch.Tensor, names: tuple[str, ...]
) -> torch.Tensor:
    """(..., F, 22, 3) positions and (..., F, 22, 3, 3) global rotations -> (..., F, K, 9)."""
    ids = joint_ids(names)
    return torch.cat([positions[..., ids, :], matrix_to_6d(global_rot[..., ids, :, :])], dim=-1)


def features_from_motion(
    rot6d: torch.Tensor, root: torch.Tensor, offsets: torch.Tensor, names: tuple[str, ...]
) -> torch.Tensor:
    """Key-joint features of a motion: local 6D (..., F, 22, 6), root (..., F, 3), offsets
    (..., 22, 3)."""
    pos, grot = fk(sixd_to_matrix(rot6d), root, offsets[..., None, :, :])
    return key_joint_features(pos, grot, names)


def subset(features: torch.Tensor, have: tuple[str, ...], want: tuple[str, ...]) -> torch.Tensor:
    """Select the `want` joints from features (..., K_have, 9) laid out as `have`."""
    return features[..., [have.index(n) for n in want], :]
