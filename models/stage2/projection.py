"""Key-joint projection inside Stage 2 sampling (spatial guidance on x_0, no gradient through
the network, in the spirit of OmniControl's inner-loop guidance): before each scheduler step
the x_0 estimate's local rotations are moved by damped least-squares IK (`models/ik.py`) so
that FK puts every key joint on its target, and the feet the model itself marks as planted
stay where they were put down. The denoiser's remaining steps then smooth what the projection
changed (the pelvis key joint goes into the root channels by imputation, not by IK).

Foot lock: for each ankle (contact channels 0, 1), frames whose predicted contact is > 0.5
form segments; within a segment the ankle's target is its horizontal position at the
segment's first frame (height as estimated), solved on the leg chain (hip, knee). A model
without contact channels has no foot lock. Floor: no foot joint goes below the floor (the
canonical y = 0; `FLOOR_CLEARANCE_M` per joint).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from models.ik import solve_ik
from models.kinematics import fk
from models.rotations import matrix_to_6d, sixd_to_matrix
from models.skeleton import FEET, JOINT_INDEX

# lowest height of each foot joint (ankles, toes) above the floor
FLOOR_CLEARANCE_M = (0.04, 0.04, 0.0, 0.0)


@dataclass(frozen=True)
class ProjectionConfig:
    iters: int = 3  # IK iterations per denoising step (0: off)
    foot_lock: bool = True  # hold predicted-planted ankles in place
    floor: bool = True  # no foot joint below the floor (y = 0 canonical)
    contact_threshold: float = 0.5
    from_step: float = 0.5  # fraction of the denoising steps run before projecting


def foot_anchors(ankle: torch.Tensor, contact: torch.Tensor) -> torch.Tensor:
    """ankle (S, N, A, 3) foot-joint positions, contact (S, N, A) bool -> (S, N, A, 3) targets: the
    position at the first frame of each contact segment (horizontal), the height as is."""
    n = ankle.shape[1]
    prev = torch.cat([torch.zeros_like(contact[:, :1]), contact[:, :-1]], dim=1)
    start = contact & ~prev
    frames = torch.arange(n).view(1, n, 1).expand_as(contact)
    idx = torch.where(start, frames, torch.zeros_like(frames)).cummax(dim=1).values
    anchor = ankle.gather(1, idx[..., None].expand_as(ankle))
    return torch.cat([anchor[..., :1], ankle[..., 1:2], anchor[..., 2:]], dim=-1)


def project(rot6d: torch.Tensor, root: torch.Tensor, offsets: torch.Tensor,
            targets: torch.Tensor, target_names: tuple[str, ...],
            contacts: torch.Tensor | None, cfg: ProjectionConfig) -> torch.Tensor:  # fmt: skip
    """rot6d (S, N, 22, 6), root (S, N, 3), targets (S, N, K, 3) canonical positions of
    `target_names`, contacts (S, N, 4) or None -> projected rot6d."""
    if cfg.iters <= 0:
        return rot6d
    keep = [i for i, n in enumerate(target_names) if n != "pelvis"]
    joints = [JOINT_INDEX[target_names[i]] for i in keep]
    tgt = targets[:, :, keep]
    active = torch.ones(tgt.shape[:-1])
    rot = sixd_to_matrix(rot6d)
    feet = [f for f in FEET if f not in joints]
    if feet and (cfg.foot_lock or cfg.floor):
        pos, _ = fk(rot, root, offsets)
        cur = pos[:, :, feet]  # (S, N, F, 3)
        ftgt, fact = cur.clone(), torch.zeros(cur.shape[:-1], dtype=torch.bool)
        if cfg.foot_lock and contacts is not None:
            ch = [FEET.index(f) for f in feet]
            on = (contacts[..., ch] > cfg.contact_threshold) & torch.tensor(
                [f in FEET[:2] for f in feet])  # ankles only: the toes follow the ankle
            ftgt = torch.where(on[..., None], foot_anchors(cur, on), ftgt)
            fact |= on
        if cfg.floor:
            low = torch.tensor([FLOOR_CLEARANCE_M[FEET.index(f)] for f in feet])
            below = cur[..., 1] < low
            ftgt[..., 1] = torch.maximum(ftgt[..., 1], low)
            fact |= below
        joints = joints + feet
        tgt = torch.cat([tgt, ftgt], dim=2)
        active = torch.cat([active, fact.to(active.dtype)], dim=2)
    if not joints:
        return rot6d
    rot = solve_ik(rot, root, offsets, joints, tgt, active, iters=cfg.iters)
    return matrix_to_6d(rot)
