"""DPM-Solver++(2M): a second-order multistep ODE solver on the data prediction (Lu et al.
2022, "DPM-Solver++: Fast Solver for Guided Sampling of Diffusion Probabilistic Models",
Alg. 2), on the same evenly spaced timesteps as DDIM.

With alpha_t = sqrt(abar_t), sigma_t = sqrt(1 - abar_t) and lambda_t = log(alpha_t / sigma_t)
(the half log-SNR), one step from s to the next kept timestep t, h = lambda_t - lambda_s:

  first order (eq. 8, = DDIM with eta = 0):  x_t = (sigma_t / sigma_s) x_s - alpha_t (e^-h - 1) x0_s
  second order (Alg. 2):                     the same with x0_s replaced by
      D = (1 + 1 / (2 r)) x0_s - 1 / (2 r) x0_s',  r = h' / h,

where x0_s' and h' are the previous step's data prediction and step. The first step is first
order (no history); so are the last two: into t = 0, where the evenly spaced grid makes h several
times the step before (lambda_0 ~ 5 against ~1 one step earlier at 6 steps over 1000), so that
the extrapolation 1 / (2 r) overshoots, and from t = 0 to t = -1 (sigma = 0: the x_0 estimate
itself, as in DDIM; the "lower order final" of the paper's Sec. 3.3). Guidance and corrections
act on x0_s before `step`, as with DDIM, and the solver's history holds the corrected
estimates (the paper's Sec. 4: the data prediction is what keeps the solver stable under
guidance). Deterministic: the generator is not used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from models.diffusion.schedule import NoiseSchedule
from models.diffusion.scheduler import Scheduler, StepOutput


@dataclass
class DPMSolverStepOutput(StepOutput):
    order: int  # 1 or 2: the order of this step's update


class DPMSolverPlusPlusScheduler(Scheduler):
    def __init__(self, schedule: NoiseSchedule, num_inference_steps: int = 10) -> None:
        super().__init__(schedule, num_inference_steps)
        self._last_x0: torch.Tensor | None = None
        self._last_h: float | None = None

    def _lambda(self, t: int) -> float:
        """lambda_t = log(alpha_t / sigma_t) = (log abar_t - log(1 - abar_t)) / 2."""
        abar = float(self.schedule.alphas_cumprod[t])
        return 0.5 * (math.log(abar) - math.log1p(-abar))

    def step(
        self,
        pred_x0: torch.Tensor,
        t: int,
        x_t: torch.Tensor,
        generator: torch.Generator | None = None,
    ) -> DPMSolverStepOutput:
        i = self.timesteps.index(t)
        if i + 1 == len(self.timesteps):  # to t = -1: sigma = 0, the estimate itself
            self._last_x0, self._last_h = None, None
            return DPMSolverStepOutput(prev_sample=pred_x0, pred_x0=pred_x0, order=1)
        t_next = self.timesteps[i + 1]
        abar_s = self.schedule.alphas_cumprod[t]
        abar_t = self.schedule.alphas_cumprod[t_next]
        h = self._lambda(t_next) - self._lambda(t)
        d, order = pred_x0, 1
        if self._last_x0 is not None and self._last_h is not None and i + 2 < len(self.timesteps):
            r = self._last_h / h
            d = (1 + 0.5 / r) * pred_x0 - (0.5 / r) * self._last_x0
            order = 2
        ratio = math.sqrt((1 - float(abar_t)) / (1 - float(abar_s)))  # sigma_t / sigma_s
        coef = -math.sqrt(float(abar_t)) * math.expm1(-h)  # -alpha_t (e^-h - 1)
        prev = ratio * x_t + coef * d
        self._last_x0, self._last_h = pred_x0, h
        return DPMSolverStepOutput(prev_sample=prev, pred_x0=pred_x0, order=order)
