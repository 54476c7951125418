"""The Stage 2 denoiser: full-body motion from key-joint trajectories.

Motion x: (B, D, N) normalized, D = 22 x 6 (local 6D rotations, the root's global) + 3
(global root translation, canonical frame) + 4 (foot contacts: left/right ankle, toe), the
paper's J x 6 + 3 plus contact channels (they let the sampler know when a foot should stay
planted; `contacts=False` trains the ablation without them, see
`docs/img/stage2_contact_ablation.png`). A base 1D U-Net conditioned on the body shape
(AdaGN) plus a ControlNet branch fed frame-wise with the key-joint condition: every
`ALL_KEY_JOINTS` joint's normalized global xyz + 6D and a per-joint availability mask (a task
uses a subset). With the branch off (scale 0) the base alone is an unconditional motion
prior: the paper's single-stage baseline guides it directly.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from models.diffusion.controlnet import ControlBranch
from models.diffusion.unet1d import UNet1d
from models.skeleton import SHAPE_DIM
from models.stage1.keyjoints import FEATURES_PER_JOINT
from models.tasks import ALL_KEY_JOINTS

N_JOINTS = 22
ROT_CH = N_JOINTS * 6
ROOT_SLICE = slice(ROT_CH, ROT_CH + 3)
CONTACT_SLICE = slice(ROT_CH + 3, ROT_CH + 7)
MOTION_CH = ROT_CH + 3 + 4


@dataclass(frozen=True)
class Stage2Config:
    frames: int = 120
    base: int = 48
    mults: tuple[int, ...] = (1, 2, 4)
    emb_dim: int = 128
    diffusion_steps: int = 1000
    contacts: bool = True  # the 4 foot-contact channels (False: the ablation without them)
    sampling_steps: int = 0  # 0: any DDIM / DDPM steps; K: distilled for its K-step DDIM grid

    @property
    def motion_channels(self) -> int:
        return ROT_CH + 3 + (4 if self.contacts else 0)

    @property
    def key_channels(self) -> int:
        return len(ALL_KEY_JOINTS) * (FEATURES_PER_JOINT + 1)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> Stage2Config:
        return cls(**{**d, "mults": tuple(d["mults"])})


class MotionDenoiser(nn.Module):
    def __init__(self, config: Stage2Config) -> None:
        super().__init__()
        self.config = config
        ch = config.motion_channels
        self.unet = UNet1d(
            ch, ch, config.base, config.mults, cond_dim=SHAPE_DIM, emb_dim=config.emb_dim
        )
        self.control = ControlBranch(self.unet, hint_channels=config.key_channels)
        k = len(ALL_KEY_JOINTS) * FEATURES_PER_JOINT
        self.register_buffer("mean", torch.zeros(ch))
        self.register_buffer("std", torch.ones(ch))
        self.register_buffer("key_mean", torch.zeros(k))
        self.register_buffer("key_std", torch.ones(k))

    def normalize(self, motion: torch.Tensor) -> torch.Tensor:
        """(B, N, D) -> (B, D, N)."""
        return ((motion - self.mean) / self.std).transpose(1, 2)

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        """(B, D, N) -> (B, N, D)."""
        return x.transpose(1, 2) * self.std + self.mean

    def hint(self, key_feats: torch.Tensor, joint_mask: torch.Tensor) -> torch.Tensor:
        """key_feats (B, N, 5, 9) in ALL_KEY_JOINTS order, joint_mask (B, 5) -> (B, 50, N)."""
        b, n = key_feats.shape[:2]
        f = (key_feats.flatten(-2) - self.key_mean) / self.key_std
        m = joint_mask[:, None, :].expand(b, n, -1)
        f = f * m.repeat_interleave(FEATURES_PER_JOINT, dim=-1)
        return torch.cat([f, m], dim=-1).transpose(1, 2)

    def forward(
        self,
        x_t: torch.Tensor,
        t: torch.Tensor,
        shape: torch.Tensor,
        hint: torch.Tensor | None = None,
        control_scale: torch.Tensor | None = None,
    ) -> torch.Tensor:
        control = None
        if hint is not None:
            control = self.control(x_t, t, shape, hint, control_scale)
        return self.unet(x_t, t, shape, control)


def motion_tensor(
    rot6d: torch.Tensor, root: torch.Tensor, contacts: torch.Tensor | None
) -> torch.Tensor:
    """(B, N, 22, 6), (B, N, 3), (B, N, 4) or None -> (B, N, D)."""
    parts = [rot6d.flatten(-2), root]
    if contacts is not None:
        parts.append(contacts.to(rot6d.dtype))
    return torch.cat(parts, dim=-1)


def split_motion(m: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
    """(B, N, D) -> rot6d (B, N, 22, 6), root (B, N, 3), contacts (B, N, 4) or None (a model
    without contact channels)."""
    contacts = m[..., CONTACT_SLICE] if m.shape[-1] >= MOTION_CH else None
    return m[..., :ROT_CH].unflatten(-1, (N_JOINTS, 6)), m[..., ROOT_SLICE], contacts
