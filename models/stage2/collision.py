"""Body-scene collision guidance for Stage 2 (the full body, not Stage 1's two boxes).

On the last denoising steps the x_0 estimate's local rotations take a few Adam steps on

  L = mean_f sum_p relu(m - SDF(T(skin(R)_p(f))))^2 / m^2          (body surface samples)
    + w_track * mean_{f,k} || FK(R)_k(f) - kj_k(f) ||^2 / (1 cm)^2   (keep the key joints)
    + w_prox  * mean || R - R_x0 ||^2                               (stay near the estimate)

with a fixed subset of the body model's surface samples, T the canonical -> world map and
SDF the scene's. Samples within `floor_band_m` of the floor do not count (standing is not a
collision), as in `models/metrics.py`. The root rotation and translation stay; the
key-joint projection runs after it, so the key joints end exact.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from models.body import BodyModel, SurfaceSamples
from models.environment import Environment, Frame
from models.kinematics import fk
from models.rotations import sixd_to_matrix
from models.skeleton import JOINT_INDEX


@dataclass(frozen=True)
class CollisionConfig:
    iters: int = 6  # Adam steps per guided denoising step
    final_iters: int = 12  # on the last one (its x_0 is the output)
    last_steps: int = 3  # guide the last k denoising steps
    lr: float = 0.02  # in 6D units
    margin_m: float = 0.02
    w_track: float = 1.0
    w_prox: float = 1.0
    points: int = 128  # surface samples used
    floor_band_m: float = 0.03


@dataclass
class BodyCollision:
    env: Environment
    frame: Frame
    body: BodyModel
    samples: SurfaceSamples
    config: CollisionConfig = CollisionConfig()

    def __post_init__(self) -> None:
        n = min(self.config.points, len(self.samples.face_index))
        self.subset = SurfaceSamples(self.samples.face_index[:n], self.samples.barycentric[:n])

    def penalty(self, rot6d: torch.Tensor, root: torch.Tensor, offsets: torch.Tensor
                ) -> torch.Tensor:  # fmt: skip
        """Per-sample collision loss (S,)."""
        c = self.config
        pts = self.body.skin_surface_points(self.subset, rot6d, root, offsets)  # (S, N, P, 3)
        w = self.frame.to_world_torch(pts)
        d = self.env.sdf(w)
        above = (w[..., 1] > self.env.floor_y + c.floor_band_m).to(d.dtype)
        pen = (c.margin_m - d).clamp_min(0.0) * above
        return pen.square().sum(-1).mean(-1) / c.margin_m**2

    def push(self, rot6d: torch.Tensor, root: torch.Tensor, offsets: torch.Tensor,
             targets: torch.Tensor, target_names: tuple[str, ...], final: bool = False
             ) -> torch.Tensor:  # fmt: skip
        """rot6d (S, N, 22, 6) -> rot6d with the body moved out of the scene (`final`: the
        last denoising step, `final_iters` Adam steps)."""
        c = self.config
        ids = [JOINT_INDEX[n] for n in target_names]
        base = rot6d.detach()
        delta = torch.zeros_like(base[:, :, 1:])  # every joint but the root
        delta.requires_grad_(True)
        opt = torch.optim.Adam([delta], lr=c.lr)
        zero = torch.zeros_like(base[:, :, :1])
        with torch.enable_grad():
            for _ in range(c.final_iters if final else c.iters):
                r = base + torch.cat([zero, delta], dim=2)
                loss = self.penalty(r, root, offsets).sum()
                if ids:
                    pos, _ = fk(sixd_to_matrix(r), root, offsets)
                    track = (pos[:, :, ids] - targets).square().sum(-1).mean((1, 2))
                    loss = loss + c.w_track * track.sum() / 1e-4
                loss = loss + c.w_prox * delta.square().mean((1, 2, 3)).sum()
                opt.zero_grad()
                loss.backward()
                opt.step()
        return base + torch.cat([zero, delta.detach()], dim=2)
