"""The interface every sampler (`DDIMScheduler`, `DDPMScheduler`, `DPMSolverPlusPlusScheduler`)
implements.

A scheduler walks `timesteps`, an evenly spaced subsequence of the training schedule's steps
from the noisiest (T - 1) down to 0; `step(pred_x0, t, x_t, generator)` maps x_t and the
denoiser's x_0 estimate at t to the sample at the next kept timestep (`prev_sample`).
Build one with `models.diffusion.make_scheduler`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import torch

from models.diffusion.schedule import NoiseSchedule


@dataclass
class StepOutput:
    prev_sample: torch.Tensor  # the sample at the next kept timestep (x_{t-1} / x_{t'})
    pred_x0: torch.Tensor  # the x_0 estimate the step used


class Scheduler(ABC):
    def __init__(self, schedule: NoiseSchedule, num_inference_steps: int) -> None:
        if not 1 <= num_inference_steps <= schedule.num_steps:
            raise ValueError(f"num_inference_steps must be in 1..{schedule.num_steps}")
        self.schedule = schedule
        # evenly spaced, from the noisiest step down to 0
        steps = torch.linspace(schedule.num_steps - 1, 0, num_inference_steps)
        self.timesteps = [round(float(t)) for t in steps]

    @abstractmethod
    def step(
        self,
        pred_x0: torch.Tensor,
        t: int,
        x_t: torch.Tensor,
        generator: torch.Generator | None = None,
    ) -> StepOutput:
        """x_t and the x_0 estimate at timestep t -> the sample at the next kept timestep."""
