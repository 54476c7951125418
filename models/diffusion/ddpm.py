"""Ancestral DDPM sampling from an x_0 prediction (Ho et al. 2020).

Posterior q(x_{t-1} | x_t, x_0) = N(mu, beta_tilde I) with (eq. 7)
  mu = sqrt(abar_{t-1}) beta_t / (1 - abar_t) x_0
       + sqrt(alpha_t) (1 - abar_{t-1}) / (1 - abar_t) x_t
  beta_tilde = (1 - abar_{t-1}) / (1 - abar_t) beta_t.

With `num_inference_steps` < T the chain runs on an evenly spaced subsequence of timesteps
with respaced betas, beta'_t = 1 - abar_t / abar_{t'} for t' the previous kept step (Nichol &
Dhariwal 2021, sec. 4): the same equations with t - 1 replaced by t'.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from models.diffusion.schedule import NoiseSchedule
from models.diffusion.scheduler import Scheduler, StepOutput


@dataclass
class DDPMStepOutput(StepOutput):
    mean: torch.Tensor  # posterior mean (guidance may shift it)
    variance: torch.Tensor  # posterior variance beta_tilde_t (scalar tensor)


class DDPMScheduler(Scheduler):
    def __init__(self, schedule: NoiseSchedule, num_inference_steps: int | None = None) -> None:
        n = schedule.num_steps if num_inference_steps is None else num_inference_steps
        super().__init__(schedule, n)
        self._prev = {
            t: (self.timesteps[i + 1] if i + 1 < n else -1) for i, t in enumerate(self.timesteps)
        }

    def posterior(
        self, x_t: torch.Tensor, x0: torch.Tensor, t: int
    ) -> tuple[torch.Tensor, torch.Tensor]:
        s = self.schedule
        t_prev = self._prev.get(t, t - 1)
        abar = s.alphas_cumprod[t]
        abar_prev = s.alphas_cumprod[t_prev] if t_prev >= 0 else torch.ones((), dtype=abar.dtype)
        beta = 1 - abar / abar_prev  # = betas[t] when t_prev = t - 1
        c0 = (abar_prev.sqrt() * beta / (1 - abar)).to(x_t.dtype)
        ct = ((1 - beta).sqrt() * (1 - abar_prev) / (1 - abar)).to(x_t.dtype)
        var = ((1 - abar_prev) / (1 - abar) * beta).to(x_t.dtype)
        return c0 * x0 + ct * x_t, var

    def step(
        self,
        pred_x0: torch.Tensor,
        t: int,
        x_t: torch.Tensor,
        generator: torch.Generator | None = None,
    ) -> DDPMStepOutput:
        mean, var = self.posterior(x_t, pred_x0, t)
        if self._prev.get(t, t - 1) >= 0:
            noise = torch.randn(x_t.shape, generator=generator, dtype=x_t.dtype)
            prev = mean + var.sqrt() * noise
        else:
            prev = mean
        return DDPMStepOutput(prev_sample=prev, pred_x0=pred_x0, mean=mean, variance=var)
