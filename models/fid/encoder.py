"""A small 1D-convolutional autoencoder over 4-s windows of 22-joint motion; its encoder's
pooled latent is the feature space of the benchmark's FID (`bench.metrics.fid`).

Why an autoencoder: the data has no labels (no action classes, no text) to train a classifier
or a text-motion contrastive model on, and a contrastive model over augmentations would learn
to ignore whatever the augmentations change. An autoencoder must keep what it needs to rebuild
the whole motion (posture, root path, velocities), so jitter, foot sliding and stiff poses move
its latent. It is trained on the training split only; the benchmark's windows are held out.

Input features per frame (`motion_features`), from global joint positions alone so that any
motion (ours, a baseline, the capture) is read the same way: the motion moved so that at frame
0 the pelvis is above the origin and the hips face +Z; joint positions relative to the
pelvis's ground point (66), the pelvis's horizontal velocity (2) and every joint's velocity
(66), normalised by the training split's per-channel mean and std. The encoder takes any length
>= 16 frames (convolutions, then a mean over time).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from models.skeleton import JOINT_INDEX, NUM_JOINTS

FEATURE_DIM = 2 * 3 * NUM_JOINTS + 2
FPS = 30.0
_L_HIP, _R_HIP = JOINT_INDEX["left_hip"], JOINT_INDEX["right_hip"]
_PELVIS = JOINT_INDEX["pelvis"]


def canonical_positions(pos: torch.Tensor) -> torch.Tensor:
    """(B, F, 22, 3) -> same, moved and turned about +Y so that at frame 0 the pelvis is above
    the origin and the hips' forward direction (across x up) is +Z."""
    p = pos - pos[:, :1, _PELVIS : _PELVIS + 1] * pos.new_tensor([1.0, 0.0, 1.0])
    across = p[:, 0, _L_HIP] - p[:, 0, _R_HIP]
    fwd = torch.stack([-across[:, 2], torch.zeros_like(across[:, 0]), across[:, 0]], -1)
    yaw = torch.atan2(fwd[:, 0], fwd[:, 2])  # heading from +Z towards +X
    c, s = torch.cos(-yaw), torch.sin(-yaw)
    x, z = p[..., 0], p[..., 2]
    cc, ss = c[:, None, None], s[:, None, None]
    return torch.stack([cc * x + ss * z, p[..., 1], -ss * x + cc * z], -1)


def motion_features(pos: torch.Tensor) -> torch.Tensor:
    """(B, F, 22, 3) global joint positions (m, Y up) -> (B, F - 1, FEATURE_DIM)."""
    p = canonical_positions(pos.float())
    ground = p[:, :, _PELVIS : _PELVIS + 1] * p.new_tensor([1.0, 0.0, 1.0])
    local = (p - ground)[:, 1:].flatten(2)
    vel = (p[:, 1:] - p[:, :-1]) * FPS
    root_vel = vel[:, :, _PELVIS, [0, 2]]
    return torch.cat([local, root_vel, vel.flatten(2)], -1)


@dataclass
class EncoderConfig:
    width: int = 128
    latent: int = 32
    frames: int = 119  # a 120-frame window's feature frames (velocities take one)


class MotionAutoencoder(nn.Module):
    def __init__(self, cfg: EncoderConfig) -> None:
        super().__init__()
        self.config = cfg
        w = cfg.width
        self.register_buffer("mean", torch.zeros(FEATURE_DIM))
        self.register_buffer("std", torch.ones(FEATURE_DIM))
        self.encoder = nn.Sequential(
            nn.Conv1d(FEATURE_DIM, w, 5, padding=2),
            nn.GELU(),
            nn.Conv1d(w, w, 4, stride=2, padding=1),
            nn.GELU(),
            nn.Conv1d(w, 2 * w, 4, stride=2, padding=1),
            nn.GELU(),
            nn.Conv1d(2 * w, 2 * w, 4, stride=2, padding=1),
            nn.GELU(),
        )
        self.to_latent = nn.Linear(2 * w, cfg.latent)
        self.short = (cfg.frames + 7) // 8
        self.from_latent = nn.Linear(cfg.latent, 2 * w * self.short)
        self.decoder = nn.Sequential(
            nn.GELU(),
            nn.ConvTranspose1d(2 * w, 2 * w, 4, stride=2, padding=1),
            nn.GELU(),
            nn.ConvTranspose1d(2 * w, w, 4, stride=2, padding=1),
            nn.GELU(),
            nn.ConvTranspose1d(w, w, 4, stride=2, padding=1),
            nn.GELU(),
            nn.Conv1d(w, FEATURE_DIM, 5, padding=2),
        )

    def normalise(self, feats: torch.Tensor) -> torch.Tensor:
        return (feats - self.mean) / self.std

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """(B, F, FEATURE_DIM) normalised features -> (B, latent)."""
        h = self.encoder(x.transpose(1, 2))
        return self.to_latent(h.mean(-1))

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        h = self.from_latent(z).view(z.shape[0], -1, self.short)
        return self.decoder(h)[..., : self.config.frames].transpose(1, 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.decode(self.encode(x))

    @torch.no_grad()
    def embed(self, positions: torch.Tensor) -> torch.Tensor:
        """(B, F, 22, 3) global joint positions -> (B, latent) FID features."""
        return self.encode(self.normalise(motion_features(positions)))


def config_dict(cfg: EncoderConfig) -> dict:
    return asdict(cfg)
