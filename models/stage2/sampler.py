"""Stage 2 sampling: DDIM (or DDPM) over the full-body denoiser with the key-joint condition,
and the single-stage baseline (the base model alone, guided through FK by the Stage 1
objective: the paper's "Ours single-stage" row).

Conditioned sampling runs without gradients (the ControlNet branch carries the key joints);
with `objective` set, every step also applies the x_0 guidance of Stage 1 to the key-joint
features computed by FK from the x_0 estimate (gradients through the denoiser and FK).
With a pelvis key joint the root translation of x_0 is imputed from it at every step.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from models.diffusion.ddim import DDIMScheduler
from models.diffusion.ddpm import DDPMScheduler
from models.diffusion.schedule import cosine_schedule
from models.stage1.guidance import Objective
from models.stage1.keyjoints import ALL_KEY_JOINTS, features_from_motion
from models.stage2.model import ROOT_SLICE, MotionDenoiser, split_motion

Progress = Callable[[int, int], None]
PELVIS = ALL_KEY_JOINTS.index("pelvis")


@dataclass
class Stage2Result:
    rot6d: torch.Tensor  # (S, N, 22, 6) local (root's global), canonical
    root: torch.Tensor  # (S, N, 3)
    contacts: torch.Tensor  # (S, N, 4) predicted contact probabilities


class Stage2Sampler:
    def __init__(self, model: MotionDenoiser) -> None:
        self.model = model.eval()
        for p in self.model.parameters():
            p.requires_grad_(False)
        self.schedule = cosine_schedule(model.config.diffusion_steps)

    def sample(self, shape: torch.Tensor, offsets: torch.Tensor, n_frames: int,
               key_feats: torch.Tensor | None = None, joint_mask: torch.Tensor | None = None,
               n_samples: int = 1, steps: int = 10, kind: str = "ddim", seed: int = 0,
               objective: Objective | None = None, task_joints: tuple[str, ...] = (),
               impute_root: bool = True,
               progress: Progress | None = None) -> Stage2Result:  # fmt: skip
        """key_feats (S, N, 5, 9) in ALL_KEY_JOINTS order + joint_mask (5,) for the
        conditioned model; None for the base alone (then `objective` guides it)."""
        m = self.model
        gen = torch.Generator().manual_seed(seed)
        if kind == "ddim":
            sched = DDIMScheduler(self.schedule, steps, eta=0.0)
        else:
            sched = DDPMScheduler(self.schedule, steps)
        pad = (-n_frames) % (2 ** (m.unet.levels - 1))
        n = n_frames + pad
        shp = shape.expand(n_samples, -1)
        hint = None
        root_known = None
        if key_feats is not None:
            kf = key_feats
            if pad:
                kf = torch.cat([kf, kf[:, -1:].expand(-1, pad, -1, -1)], dim=1)
            mask = joint_mask.expand(n_samples, -1).float()
            hint = m.hint(kf, mask)
            if impute_root and bool(joint_mask[PELVIS] > 0):
                root_known = (kf[:, :, PELVIS, :3] - m.mean[ROOT_SLICE]) / m.std[ROOT_SLICE]
        x = torch.randn((n_samples, m.mean.numel(), n), generator=gen)
        for i, t in enumerate(sched.timesteps):
            tt = torch.full((n_samples,), t, dtype=torch.long)
            if objective is not None:
                with torch.enable_grad():
                    xg = x.detach().requires_grad_(True)
                    x0 = m(xg, tt, shp, hint)
                    rot6d, root, _ = split_motion(m.denormalize(x0)[:, :n_frames])
                    feats = features_from_motion(rot6d, root, offsets, task_joints)
                    (grad,) = torch.autograd.grad(objective.total(feats).sum(), xg)
                c = objective.config
                rms = grad.square().mean((1, 2), keepdim=True).sqrt().clamp_min(1e-8)
                x0 = x0.detach() - (c.scale * grad / rms).clamp(-c.max_step, c.max_step)
            else:
                with torch.no_grad():
                    x0 = m(x, tt, shp, hint)
            if root_known is not None:
                x0 = x0.clone()
                x0[:, ROOT_SLICE] = root_known.transpose(1, 2)
            x = sched.step(x0, t, x, generator=gen).prev_sample.detach()
            if progress is not None:
                progress(i + 1, len(sched.timesteps))
        rot6d, root, contacts = split_motion(m.denormalize(x0)[:, :n_frames])
        return Stage2Result(rot6d.detach(), root.detach(), contacts.detach())
