"""A ControlNet branch for `UNet1d` (Zhang, Rao, Agrawala 2023, adapted to 1D as in the paper's
3.1.2 and 3.2): a trainable copy of the denoiser's encoder that also sees a frame-wise hint,
joined to the base through zero-initialized 1x1 convolutions, so that a fresh branch changes
nothing and training grows its influence from zero.

    h_0 = inp(x_t) + Z_in(hint_encoder(c));   residual_i = Z_i(skip_i),  residual_mid = Z_m(h)

The residuals are added to the base's skips and bottleneck (`UNet1d.forward(control=...)`).
`scale` (B,) lets a batch mix samples with and without the branch (condition dropout in
training, the "w/o feature" ablation at sampling time).
"""

from __future__ import annotations

import copy

import torch
from torch import nn

from models.diffusion.activations import Mish
from models.diffusion.unet1d import UNet1d


def zero_conv(c_in: int, c_out: int) -> nn.Conv1d:
    conv = nn.Conv1d(c_in, c_out, 1)
    nn.init.zeros_(conv.weight)
    nn.init.zeros_(conv.bias)
    return conv


class ControlBranch(nn.Module):
    def __init__(self, base: UNet1d, hint_channels: int, hint_width: int = 64) -> None:
        super().__init__()
        enc = copy.deepcopy(base)
        del enc.up, enc.out  # only the encoder is copied
        self.encoder = enc
        widths = base.skip_channels
        self.hint = nn.Sequential(
            nn.Conv1d(hint_channels, hint_width, 3, padding=1),
            Mish(),
            nn.Conv1d(hint_width, hint_width, 3, padding=1),
            Mish(),
            zero_conv(hint_width, widths[0]),
        )
        self.zero = nn.ModuleList(
            [zero_conv(w, w) for w in widths] + [zero_conv(widths[-1], widths[-1])]
        )

    def forward(
        self,
        x: torch.Tensor,
        t: torch.Tensor,
        cond: torch.Tensor | None,
        hint: torch.Tensor,
        scale: torch.Tensor | None = None,
    ) -> list[torch.Tensor]:
        emb = self.encoder.embed(t, cond)
        h, skips = self.encoder.encode(x, emb, added=self.hint(hint))
        out = [z(s) for z, s in zip(self.zero, [*skips, h], strict=True)]
        if scale is not None:
            out = [o * scale[:, None, None] for o in out]
        return out
