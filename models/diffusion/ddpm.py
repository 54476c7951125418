"""Ancestral DDPM sampling from an x_0 prediction (Ho et al. 2020).

Posterior q(x_{t-1} | x_t, x_0) = N(mu, beta_tilde I) with (eq. 7)
  mu = sqrt(abar_{t-1}) beta_t / (1 - abar_t) x_0
       + sqrt(alpha_t) (1 - abar_{t-1}) / (1 - abar_t) x_t
  beta_tilde = (1 - abar_{t-1}) / (1 - abar_t) beta_t.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from models.diffusion.schedule import NoiseSchedule


@dataclass
class DDPMStepOutput:
    prev_sample: torch.Tensor  # x_{t-1}
    mean: torch.Tensor  # posterior mean (guidance may shift it)
    variance: torch.Tensor  # posterior variance beta_tilde_t (scalar tensor)
    pred_x0: torch.Tensor


class DDPMScheduler:
    def __init__(self, schedule: NoiseSchedule, num_inference_steps: int | None = None) -> None:
        self.schedule = schedule
        self.timesteps = list(range(schedule.num_steps - 1, -1, -1))
        if num_inference_steps is not None and num_inference_steps != schedule.num_steps:
            raise ValueError("DDPM runs every training step; use DDIM for fewer steps")

    def posterior(self, x_t: torch.Tensor, x0: torch.Tensor, t: int
                  ) -> tuple[torch.Tensor, torch.Tensor]:  # fmt: skip
        s = self.schedule
        beta = s.betas[t]
        abar = s.alphas_cumprod[t]
        abar_prev = s.alphas_cumprod[t - 1] if t > 0 else torch.ones((), dtype=abar.dtype)
        c0 = (abar_prev.sqrt() * beta / (1 - abar)).to(x_t.dtype)
        ct = ((1 - beta).sqrt() * (1 - abar_prev) / (1 - abar)).to(x_t.dtype)
        var = ((1 - abar_prev) / (1 - abar) * beta).to(x_t.dtype)
        return c0 * x0 + ct * x_t, var

    def step(self, pred_x0: torch.Tensor, t: int, x_t: torch.Tensor,
             generator: torch.Generator | None = None) -> DDPMStepOutput:  # fmt: skip
        mean, var = self.posterior(x_t, pred_x0, t)
        if t > 0:
            noise = torch.randn(x_t.shape, generator=generator, dtype=x_t.dtype)
            prev = mean + var.sqrt() * noise
        else:
            prev = mean
        return DDPMStepOutput(prev, mean, var, pred_x0)
