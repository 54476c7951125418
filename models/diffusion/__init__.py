"""Diffusion building blocks: the noise schedule, one sampler per module and `make_scheduler`,
the one way callers build a sampler (`Scheduler` in `models.diffusion.scheduler`)."""

from __future__ import annotations

from models.diffusion.ddim import DDIMScheduler
from models.diffusion.ddpm import DDPMScheduler
from models.diffusion.dpmsolver import DPMSolverPlusPlusScheduler
from models.diffusion.schedule import NoiseSchedule
from models.diffusion.scheduler import Scheduler

SCHEDULER_KINDS = ("ddim", "ddpm", "dpmpp")


def make_scheduler(kind: str, schedule: NoiseSchedule, steps: int, eta: float = 0.0) -> Scheduler:
    """A sampler over `steps` evenly spaced timesteps of `schedule`: "ddim" (eta: its noise
    scale, 0 = deterministic), "ddpm" (respaced when steps < T) or "dpmpp" (DPM-Solver++(2M),
    deterministic); eta is DDIM's only."""
    if kind == "ddim":
        return DDIMScheduler(schedule, steps, eta=eta)
    if kind == "ddpm":
        return DDPMScheduler(schedule, steps)
    if kind == "dpmpp":
        return DPMSolverPlusPlusScheduler(schedule, steps)
    raise ValueError(f"unknown sampler {kind!r} ({' | '.join(SCHEDULER_KINDS)})")


__all__ = ["SCHEDULER_KINDS", "Scheduler", "make_scheduler"]
