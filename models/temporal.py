"""Temporal filters over the frame axis of batched motion tensors (S, N, ...)."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F


def gaussian_smooth(x: torch.Tensor, sigma: float) -> torch.Tensor:
    """Gaussian low-pass along dim 1 (sigma in frames, edges replicated); (S, N, ...)."""
    if sigma <= 0:
        return x
    r = max(1, math.ceil(3 * sigma))
    t = torch.arange(-r, r + 1, dtype=x.dtype)
    w = torch.exp(-0.5 * (t / sigma) ** 2)
    w = (w / w.sum()).view(1, 1, -1)
    s, n = x.shape[:2]
    flat = x.reshape(s, n, -1).transpose(1, 2).reshape(-1, 1, n)
    y = F.conv1d(F.pad(flat, (r, r), mode="replicate"), w)
    return y.reshape(s, -1, n).transpose(1, 2).reshape(x.shape)


def median_filter_bool(x: torch.Tensor, width: int = 5) -> torch.Tensor:
    """Majority vote over `width` frames (odd) along dim 1 of a bool tensor (S, N, ...):
    removes flicker shorter than width // 2 + 1 frames."""
    r = width // 2
    s, n = x.shape[:2]
    flat = x.reshape(s, n, -1).transpose(1, 2).float()  # (S, C, N)
    padded = F.pad(flat, (r, r), mode="replicate")
    votes = padded.unfold(-1, width, 1).sum(-1)  # (S, C, N)
    return (votes > r).transpose(1, 2).reshape(x.shape)
