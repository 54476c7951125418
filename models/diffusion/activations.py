"""Mish (Misra 2019), mish(x) = x * tanh(softplus(x)), in a form that is cheaper on the CPU.

With e = exp(x), tanh(softplus(x)) = tanh(log(1 + e)) = ((1 + e)^2 - 1) / ((1 + e)^2 + 1)
= n / (n + 2) with n = e (e + 2): one exp and one division instead of exp, log1p and tanh
(torch's CPU kernel). The derivative reuses them: d/dx tanh(softplus(x)) = (1 - w^2) sigmoid(x)
with w = n / (n + 2) and sigmoid(x) = e / (1 + e), so mish'(x) = w + x (1 - w^2) sigmoid(x).
The same function as `torch.nn.Mish` to float rounding (a drop-in for trained weights); for
x > 20, w = 1 in float32, so x is clamped there before the exp (no overflow).
"""

from __future__ import annotations

import torch
from torch import nn

_CLAMP = 20.0


def _tanh_softplus(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """w = tanh(softplus(x)) and e = exp(x) (clamped)."""
    e = torch.exp(x.clamp(max=_CLAMP))
    n = e * (e + 2.0)
    return n / (n + 2.0), e


class _MishFn(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x: torch.Tensor) -> torch.Tensor:
        w, e = _tanh_softplus(x)
        ctx.save_for_backward(x, w, e)
        return x * w

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:
        x, w, e = ctx.saved_tensors
        return grad * (w + x * (1.0 - w * w) * (e / (1.0 + e)))


def mish(x: torch.Tensor) -> torch.Tensor:
    if x.requires_grad and torch.is_grad_enabled():
        return _MishFn.apply(x)
    return x * _tanh_softplus(x)[0]


class Mish(nn.Module):
    """`torch.nn.Mish`, computed by `mish` (no parameters: checkpoints load unchanged)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return mish(x)
