"""The cosine noise schedule (Nichol & Dhariwal 2021, "Improved DDPM", eq. 17) and the forward
process q(x_t | x_0) = N(sqrt(abar_t) x_0, (1 - abar_t) I) (Ho et al. 2020, eq. 4).

Timesteps are 0-based: t = 0 is the least noisy step, t = T - 1 the noisiest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class NoiseSchedule:
    betas: torch.Tensor  # (T,) float64
    alphas_cumprod: torch.Tensor  # (T,) abar_t

    @property
    def num_steps(self) -> int:
        return int(self.betas.shape[0])

    def abar(self, t: torch.Tensor) -> torch.Tensor:
        """abar_t for integer timesteps t (any shape); abar_{-1} = 1."""
        padded = torch.cat([self.alphas_cumprod.new_ones(1), self.alphas_cumprod])
        return padded[t + 1]

    def q_sample(self, x0: torch.Tensor, t: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """x_t = sqrt(abar_t) x_0 + sqrt(1 - abar_t) eps, with t of shape (batch,)."""
        a = self.abar(t).to(x0.dtype).reshape(-1, *([1] * (x0.dim() - 1)))
        return a.sqrt() * x0 + (1 - a).sqrt() * noise

    def eps_from_x0(self, x_t: torch.Tensor, x0: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """Invert q_sample for the noise, given an x_0 estimate."""
        a = self.abar(t).to(x_t.dtype).reshape(-1, *([1] * (x_t.dim() - 1)))
        return (x_t - a.sqrt() * x0) / (1 - a).sqrt()


def cosine_schedule(
    num_steps: int = 1000, s: float = 0.008, max_beta: float = 0.999
) -> NoiseSchedule:
    """abar(t) = f(t) / f(0), f(t) = cos^2(((t / T) + s) / (1 + s) * pi / 2); betas clipped."""

    def f(t: float) -> float:
        return math.cos((t / num_steps + s) / (1 + s) * math.pi / 2) ** 2

    betas = torch.tensor(
        [min(1 - f(i + 1) / f(i), max_beta) for i in range(num_steps)], dtype=torch.float64
    )
    return NoiseSchedule(betas, torch.cumprod(1 - betas, dim=0))
