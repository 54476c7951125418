"""DDIM sampling from an x_0 prediction (Song et al. 2021, eq. 12), on a subsequence of the
training timesteps.

  x_{t'} = sqrt(abar_{t'}) x_0 + sqrt(1 - abar_{t'} - sigma^2) eps_hat + sigma z,
  sigma = eta sqrt((1 - abar_{t'}) / (1 - abar_t)) sqrt(1 - abar_t / abar_{t'}),
with eps_hat recovered from x_t and the x_0 estimate; eta = 0 is deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from models.diffusion.schedule import NoiseSchedule
from models.diffusion.scheduler import Scheduler, StepOutput


@dataclass
class DDIMStepOutput(StepOutput):
    sigma: torch.Tensor  # the step's noise scale (scalar tensor)


class DDIMScheduler(Scheduler):
    def __init__(
        self, schedule: NoiseSchedule, num_inference_steps: int = 50, eta: float = 0.0
    ) -> None:
        super().__init__(schedule, num_inference_steps)
        self.eta = eta

    def prev_timestep(self, t: int) -> int:
        i = self.timesteps.index(t)
        return self.timesteps[i + 1] if i + 1 < len(self.timesteps) else -1

    def step(
        self,
        pred_x0: torch.Tensor,
        t: int,
        x_t: torch.Tensor,
        generator: torch.Generator | None = None,
    ) -> DDIMStepOutput:
        s = self.schedule
        t_prev = self.prev_timestep(t)
        abar = s.alphas_cumprod[t]
        abar_prev = s.alphas_cumprod[t_prev] if t_prev >= 0 else torch.ones((), dtype=abar.dtype)
        eps = s.eps_from_x0(x_t, pred_x0, torch.tensor([t]))
        sigma = self.eta * ((1 - abar_prev) / (1 - abar)).sqrt() * (1 - abar / abar_prev).sqrt()
        dir_coef = (1 - abar_prev - sigma**2).clamp_min(0).sqrt()
        prev = abar_prev.sqrt().to(x_t.dtype) * pred_x0 + dir_coef.to(x_t.dtype) * eps
        if t_prev >= 0 and self.eta > 0:
            prev = prev + sigma.to(x_t.dtype) * torch.randn(
                x_t.shape, generator=generator, dtype=x_t.dtype
            )
        return DDIMStepOutput(prev_sample=prev, pred_x0=pred_x0, sigma=sigma)
