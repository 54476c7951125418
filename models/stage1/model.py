"""The Stage 1 denoiser: a 1D temporal U-Net over key-joint features plus the suggestive-path
ControlNet branch.

x_t: (B, C, N) with C = K * 9 normalized key-joint features (global xyz + global 6D per key
joint). The U-Net sees [x_t, known * mask, mask]: `known` holds the start state (every key
joint at frame 0) and any goals (a joint's xyz at a frame), `mask` says which entries are
given; this inpainting condition lets one model serve goals at any joint and frame. Body
shape (10,) conditions every block through AdaGN. The branch sees the path (N, 3) and the BPS
features along it (S placements x B basis distances, each projected to `bps_width` and
interpolated linearly to the N frames). The model predicts x_0.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import nn

from models.diffusion.controlnet import ControlBranch
from models.diffusion.unet1d import UNet1d
from models.skeleton import SHAPE_DIM
from models.stage1.keyjoints import FEATURES_PER_JOINT
from models.tasks import TASK_KEY_JOINTS


@dataclass(frozen=True)
class Stage1Config:
    task: str = "reach"
    frames: int = 120
    base: int = 32
    mults: tuple[int, ...] = (1, 2, 4)
    emb_dim: int = 128
    bps_points: int = 256
    bps_samples: int = 8
    bps_width: int = 32
    diffusion_steps: int = 1000
    sampling_steps: int = 0  # 0: any DDIM / DDPM steps; K: distilled for its K-step DDIM grid

    @property
    def joints(self) -> tuple[str, ...]:
        return TASK_KEY_JOINTS[self.task]

    @property
    def channels(self) -> int:
        return len(self.joints) * FEATURES_PER_JOINT

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> Stage1Config:
        return cls(**{**d, "mults": tuple(d["mults"])})


class KeyJointDenoiser(nn.Module):
    def __init__(self, config: Stage1Config) -> None:
        super().__init__()
        self.config = config
        c = config.channels
        self.unet = UNet1d(
            3 * c, c, config.base, config.mults, cond_dim=SHAPE_DIM, emb_dim=config.emb_dim
        )
        self.bps_proj = nn.Linear(config.bps_points, config.bps_width)
        self.control = ControlBranch(self.unet, hint_channels=3 + config.bps_width)
        self.register_buffer("mean", torch.zeros(c))
        self.register_buffer("std", torch.ones(c))

    # ---- feature layout
    def normalize(self, feats: torch.Tensor) -> torch.Tensor:
        """(B, N, K, 9) meters / 6D -> (B, C, N) normalized."""
        x = feats.flatten(-2)
        return ((x - self.mean) / self.std).transpose(1, 2)

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        """(B, C, N) -> (B, N, K, 9)."""
        y = x.transpose(1, 2) * self.std + self.mean
        return y.unflatten(-1, (-1, FEATURES_PER_JOINT))

    def hint(self, path: torch.Tensor, bps: torch.Tensor) -> torch.Tensor:
        """path (B, N, 3) canonical meters, bps (B, S, P) meters -> (B, 3 + w, N)."""
        f = self.bps_proj(bps).transpose(1, 2)  # (B, w, S)
        f = F.interpolate(f, size=path.shape[1], mode="linear", align_corners=True)
        return torch.cat([path.transpose(1, 2), f], dim=1)

    def forward(
        self,
        x_t: torch.Tensor,
        t: torch.Tensor,
        known: torch.Tensor,
        mask: torch.Tensor,
        shape: torch.Tensor,
        hint: torch.Tensor | None = None,
        control_scale: torch.Tensor | None = None,
        control_grad: bool = True,
    ) -> torch.Tensor:
        """x_0 from x_t; `control_grad` off: the branch's residuals are constants to autograd
        (a backward pass through the base U-Net only)."""
        inp = torch.cat([x_t, known * mask, mask], dim=1)
        control = None
        if hint is not None:
            with torch.set_grad_enabled(control_grad and torch.is_grad_enabled()):
                control = self.control(inp, t, shape, hint, control_scale)
        return self.unet(inp, t, shape, control)
