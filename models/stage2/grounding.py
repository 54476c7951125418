"""The feet on the floor, measured on the skinned mesh: the last correction of a motion.

Stage 2's projection works on joints; a foot's vertices reach lower than its joints once the
foot pitches (the toes of a heel raised off the floor), so a joint constraint alone lets the
mesh sink a few centimetres, or hover. `ground_feet` measures each foot's lowest vertex per
frame (canonical floor y = 0) and moves that foot's ankle and toe joints by damped
least-squares IK on the leg (`models/ik.py`):

- floor: a foot whose lowest vertex is below the floor comes up by that depth;
- support: where both feet are off the floor by more than `support_m`, the lower one comes
  down onto it (a reach, a sit and a walk always have a foot on the ground).

The vertical corrections are low-passed in time (`sigma` frames) so the foot does not jitter,
and the measure-and-solve loop runs `rounds` times so the peaks the filter softened are met.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from models.body import BodyModel
from models.ik import solve_ik
from models.kinematics import fk
from models.rotations import matrix_to_6d, sixd_to_matrix
from models.skeleton import JOINT_INDEX
from models.temporal import gaussian_smooth

SIDES = ("left", "right")


@dataclass(frozen=True)
class GroundingConfig:
    rounds: int = 4  # measure-and-solve rounds
    iters: int = 4  # IK iterations per round
    damping: float = 0.01  # DLS damping (m^2)
    support_m: float = 0.01  # a lowest foot vertex higher than this is off the floor
    sigma: float = 1.5  # low-pass (frames) of the corrections
    tolerance_m: float = 0.002  # stop when no correction is larger


def foot_vertex_ids(body: BodyModel) -> list[np.ndarray]:
    """The vertices of each foot (left, right): ankle + toe skin weight > 0.5."""
    w = body.dense_weights
    return [
        np.flatnonzero(w[:, JOINT_INDEX[f"{s}_ankle"]] + w[:, JOINT_INDEX[f"{s}_foot"]] > 0.5)
        for s in SIDES
    ]


def foot_soles(
    body: BodyModel,
    feet: list[np.ndarray],
    rot: torch.Tensor,
    root: torch.Tensor,
    offsets: torch.Tensor,
) -> torch.Tensor:
    """(..., N, 2) lowest vertex height of each foot; rot (..., N, 22, 3, 3) local."""
    pos, grot = fk(rot, root, offsets)
    ids = np.concatenate(feet)
    v = body.skin_from_globals(grot, pos, offsets, ids)[..., 1]  # (..., N, V)
    n = len(feet[0])
    return torch.stack([v[..., :n].min(-1).values, v[..., n:].min(-1).values], -1)


def corrections(soles: torch.Tensor, cfg: GroundingConfig) -> torch.Tensor:
    """(..., N, 2) foot soles -> (..., N, 2) vertical moves: sunk feet up, and the lower foot
    down where neither is on the floor."""
    up = (-soles).clamp_min(0.0)
    low, which = soles.min(-1)
    down = torch.where(low > cfg.support_m, low, torch.zeros_like(low))
    move = up.clone()
    for side in (0, 1):
        move[..., side] = move[..., side] - torch.where(which == side, down, 0.0)
    return move


def ground_feet(
    body: BodyModel,
    rot6d: torch.Tensor,
    root: torch.Tensor,
    offsets: torch.Tensor,
    cfg: GroundingConfig | None = None,
    keep_first: bool = True,
) -> torch.Tensor:
    """rot6d (S, N, 22, 6), root (S, N, 3) canonical -> rot6d with the feet on the floor
    (`keep_first`: frame 0, the start pose, is not changed)."""
    cfg = cfg or GroundingConfig()
    feet = foot_vertex_ids(body)
    joints = [JOINT_INDEX[f"{s}_{j}"] for j in ("ankle", "foot") for s in SIDES]
    side_of = torch.tensor([0, 1, 0, 1])
    rot = sixd_to_matrix(rot6d)
    with torch.no_grad():
        for _ in range(cfg.rounds):
            move = corrections(foot_soles(body, feet, rot, root, offsets), cfg)
            if move.abs().max() < cfg.tolerance_m:
                break
            if keep_first:
                move[:, 0] = 0.0
            smooth = gaussian_smooth(move[..., None], cfg.sigma)[..., 0]
            # keep the full correction where a foot sinks: the filter must not leave it below
            move = torch.where(move > 0, torch.maximum(move, smooth), smooth)
            if keep_first:  # the start pose stays exact
                move[:, 0] = 0.0
            pos, _ = fk(rot, root, offsets)
            target = pos[:, :, joints].clone()
            target[..., 1] += move[:, :, side_of]
            rot = solve_ik(rot, root, offsets, joints, target, iters=cfg.iters, damping=cfg.damping)
    return matrix_to_6d(rot)
