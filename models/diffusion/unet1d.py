"""A 1D temporal U-Net denoiser (after GMD's trajectory model, `TemporalUnet`).

Input (B, C, N): a feature sequence of N frames. Blocks are Conv1d(k=5) -> GroupNorm(8) ->
Mish, conditioned on the diffusion timestep and an optional condition vector through AdaGN:
GroupNorm's output is scaled and shifted by (1 + scale, shift) predicted from the embedding,
with the projection zero-initialized so that a fresh block ignores its conditioning. The
encoder halves N at each level, the decoder doubles it back with skip connections; N must be
divisible by 2 ** (levels - 1). `encode()` returns the skips so that a ControlNet branch can
add to them (`forward(..., control=...)`).
"""

from __future__ import annotations

import math

import torch
from torch import nn

from models.diffusion.activations import Mish


def timestep_embedding(t: torch.Tensor, dim: int) -> torch.Tensor:
    """Sinusoidal embedding of integer timesteps (B,) -> (B, dim) (Vaswani et al. 2017)."""
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, device=t.device) / half)
    args = t.float()[:, None] * freqs[None]
    return torch.cat([torch.cos(args), torch.sin(args)], dim=-1)


class ResBlock1d(nn.Module):
    def __init__(self, c_in: int, c_out: int, emb_dim: int, kernel: int = 5) -> None:
        super().__init__()
        pad = kernel // 2
        self.conv1 = nn.Conv1d(c_in, c_out, kernel, padding=pad)
        self.norm1 = nn.GroupNorm(8, c_out)
        self.conv2 = nn.Conv1d(c_out, c_out, kernel, padding=pad)
        self.norm2 = nn.GroupNorm(8, c_out)
        self.act = Mish()
        self.ada = nn.Linear(emb_dim, 2 * c_out)  # AdaGN scale / shift, zero-initialized
        nn.init.zeros_(self.ada.weight)
        nn.init.zeros_(self.ada.bias)
        self.skip = nn.Conv1d(c_in, c_out, 1) if c_in != c_out else nn.Identity()

    def forward(self, x: torch.Tensor, emb: torch.Tensor) -> torch.Tensor:
        h = self.act(self.norm1(self.conv1(x)))
        scale, shift = self.ada(emb)[..., None].chunk(2, dim=1)
        h = self.act(self.norm2(self.conv2(h)) * (1 + scale) + shift)
        return h + self.skip(x)


class UNet1d(nn.Module):
    def __init__(
        self,
        in_channels: int,
        out_channels: int | None = None,
        base: int = 64,
        mults: tuple[int, ...] = (1, 2, 4),
        cond_dim: int = 0,
        emb_dim: int = 256,
    ) -> None:
        super().__init__()
        out_channels = out_channels or in_channels
        self.emb_dim = emb_dim
        self.levels = len(mults)
        self.time_mlp = nn.Sequential(
            nn.Linear(emb_dim, emb_dim), Mish(), nn.Linear(emb_dim, emb_dim)
        )
        self.cond_mlp = nn.Linear(cond_dim, emb_dim) if cond_dim else None
        widths = [base * m for m in mults]
        self.inp = nn.Conv1d(in_channels, widths[0], 5, padding=2)
        self.down = nn.ModuleList()
        c = widths[0]
        for i, w in enumerate(widths):
            pool = nn.Conv1d(w, w, 3, stride=2, padding=1) if i < len(widths) - 1 else None
            self.down.append(
                nn.ModuleList(
                    [ResBlock1d(c, w, emb_dim), ResBlock1d(w, w, emb_dim), pool or nn.Identity()]
                )
            )
            c = w
        self.mid = nn.ModuleList([ResBlock1d(c, c, emb_dim), ResBlock1d(c, c, emb_dim)])
        self.up = nn.ModuleList()
        for i, w in reversed(list(enumerate(widths))):
            upsample = (
                nn.ConvTranspose1d(c, c, 4, stride=2, padding=1)
                if i < len(widths) - 1
                else nn.Identity()
            )
            self.up.append(
                nn.ModuleList([upsample, ResBlock1d(c + w, w, emb_dim), ResBlock1d(w, w, emb_dim)])
            )
            c = w
        self.out = nn.Conv1d(c, out_channels, 1)
        self.skip_channels = widths

    def embed(self, t: torch.Tensor, cond: torch.Tensor | None) -> torch.Tensor:
        emb = self.time_mlp(timestep_embedding(t, self.emb_dim))
        if self.cond_mlp is not None and cond is not None:
            emb = emb + self.cond_mlp(cond)
        return emb

    def encode(
        self, x: torch.Tensor, emb: torch.Tensor, added: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """Encoder pass; `added` (B, widths[0], N) is summed after the input conv (the
        ControlNet hint)."""
        h = self.inp(x)
        if added is not None:
            h = h + added
        skips = []
        for block1, block2, pool in self.down:
            h = block2(block1(h, emb), emb)
            skips.append(h)
            h = pool(h)
        for block in self.mid:
            h = block(h, emb)
        return h, skips

    def forward(
        self,
        x: torch.Tensor,
        t: torch.Tensor,
        cond: torch.Tensor | None = None,
        control: list[torch.Tensor] | None = None,
    ) -> torch.Tensor:
        """x (B, C, N), t (B,), cond (B, cond_dim); control: residuals added to the skips
        (and, as its last element, to the bottleneck), as a ControlNet branch produces."""
        if x.shape[-1] % (2 ** (self.levels - 1)):
            raise ValueError(
                f"sequence length {x.shape[-1]} not divisible by {2 ** (self.levels - 1)}"
            )
        emb = self.embed(t, cond)
        h, skips = self.encode(x, emb)
        if control is not None:
            skips = [s + c for s, c in zip(skips, control[:-1], strict=True)]
            h = h + control[-1]
        for (upsample, block1, block2), skip in zip(self.up, reversed(skips), strict=True):
            h = upsample(h)
            h = block2(block1(torch.cat([h, skip], dim=1), emb), emb)
        return self.out(h)
