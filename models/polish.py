"""IK polish after sampling (an option, off by default): gradient steps that put FK of the
body on Stage 1's key joints."""

from __future__ import annotations

import torch

from models.adam import Adam
from models.kinematics import fk
from models.rotations import sixd_to_matrix
from models.skeleton import JOINT_INDEX


def polish(
    rot6d: torch.Tensor,
    root: torch.Tensor,
    offsets: torch.Tensor,
    kf: torch.Tensor,
    joints: tuple[str, ...],
    steps: int = 40,
    lr: float = 0.01,
) -> tuple[torch.Tensor, torch.Tensor]:
    """IK polish: Adam steps on the 6D rotations and root so that FK puts the key joints on
    Stage 1's trajectory, with a penalty on departing from the sampled motion (strong on the
    root, so that the arms and spine do the work and the feet stay planted)."""
    ids = [JOINT_INDEX[j] for j in joints]
    r = rot6d.clone().requires_grad_(True)
    t = root.clone().requires_grad_(True)
    opt = Adam([r, t], lr=lr)
    target = kf[..., :3]
    for _ in range(steps):
        with torch.enable_grad():
            pos, _ = fk(sixd_to_matrix(r), t, offsets)
            loss = (
                (pos[..., ids, :] - target).square().sum(-1).mean()
                + 0.1 * (r - rot6d).square().mean()
                + 10.0 * (t - root).square().mean()
            )
            opt.zero_grad()
            loss.backward()
        opt.step()
    return r.detach(), t.detach()
