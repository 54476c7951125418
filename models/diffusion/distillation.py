"""The target of progressive distillation (Salimans & Ho 2022, "Progressive Distillation for
Fast Sampling of Diffusion Models", Alg. 2, x_0 form), shared by the Stage 1 and Stage 2
distillers (`models/stage1/distill.py`, `models/stage2/distill.py`).

A student learns, on its own DDIM grid t_0 > ... > t_{K-1} = 0, to make in one deterministic
DDIM step the move its teacher makes in two. For x_t at a grid timestep t with successor t''
and the midpoint t' = (t + t'') / 2:

  x_t'   = DDIM(x_t,  T(x_t, t),   t -> t')                           (teacher, DDIM eq. 12)
  x_t''  = DDIM(x_t', T(x_t', t'), t' -> t'')                         (teacher)
  target = (x_t'' - r x_t) / (sqrt(abar_t'') - r sqrt(abar_t)),  r = sigma_t'' / sigma_t

so that DDIM(x_t, target, t -> t'') = x_t'' (the x~ of their Alg. 2); on the last grid step
(t = 0, successor none) the target is the teacher's own x_0.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import torch
from torch import nn

from models.diffusion import make_scheduler
from models.diffusion.schedule import NoiseSchedule
from models.training import loss_png, save_checkpoint

Denoise = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]  # (x_t, t) -> x_0


def student_grid(sched: NoiseSchedule, steps: int) -> torch.Tensor:
    """The student's DDIM timesteps followed by -1 (the clean end)."""
    return torch.tensor([*make_scheduler("ddim", sched, steps).timesteps, -1])


def ddim_move(
    sched: NoiseSchedule, x_t: torch.Tensor, x0: torch.Tensor, t: torch.Tensor, t_to: torch.Tensor
) -> torch.Tensor:
    """Deterministic DDIM from x_t at per-sample t to t_to (-1: the clean end), eq. 12 with
    eta = 0."""
    a_to = sched.abar(t_to).float().view(-1, 1, 1)
    return a_to.sqrt() * x0 + (1 - a_to).sqrt() * sched.eps_from_x0(x_t, x0, t)


@torch.no_grad()
def two_step_target(
    teacher: Denoise,
    sched: NoiseSchedule,
    x_t: torch.Tensor,
    t: torch.Tensor,
    t_next: torch.Tensor,
) -> torch.Tensor:
    """The x_0 a one-step student must predict at t to land where two teacher steps land
    (module docstring). `teacher` is the teacher's x_0 with whatever the sampler imputes
    into it; `t_next` = -1 marks the last step (the target: the teacher's x_0)."""
    first = teacher(x_t, t)
    last = t_next < 0
    t_mid = torch.where(last, t, (t + t_next) // 2)
    x_mid = ddim_move(sched, x_t, first, t, t_mid)
    second = teacher(x_mid, t_mid)
    x_end = ddim_move(sched, x_mid, second, t_mid, t_next)
    a = sched.abar(t).float().view(-1, 1, 1)
    a_end = sched.abar(t_next).float().view(-1, 1, 1)
    r = ((1 - a_end) / (1 - a)).sqrt()
    target = (x_end - r * x_t) / (a_end.sqrt() - r * a.sqrt())
    return torch.where(last.view(-1, 1, 1), first, target)


def student_of(teacher: nn.Module, teacher_path: Path, steps: int) -> nn.Module:
    """A trainable copy of `teacher` whose config records `sampling_steps = steps`; the
    teacher is frozen, and refused if it is itself distilled. The model class takes its
    config (`Stage1Config` / `Stage2Config`, each with `sampling_steps`)."""
    for p in teacher.parameters():
        p.requires_grad_(False)
    tcfg = teacher.config
    if tcfg.sampling_steps:
        raise ValueError(f"{teacher_path} is itself distilled ({tcfg.sampling_steps} steps)")
    cfg = type(tcfg).from_dict({**tcfg.to_dict(), "sampling_steps": steps})
    student = type(teacher)(cfg)
    student.load_state_dict(teacher.state_dict())
    return student


def narrow_student_of(teacher: nn.Module, teacher_path: Path, base: int) -> nn.Module:
    """A fresh model like `teacher` at U-Net base width `base` (any steps), with the teacher's
    normalization buffers; the teacher is frozen, and refused if it is distilled for a grid
    (knowledge distillation: `distill_width` of `models/stage1/distill.py` and
    `models/stage2/distill.py`)."""
    teacher.eval()
    for p in teacher.parameters():
        p.requires_grad_(False)
    tcfg = teacher.config
    if tcfg.sampling_steps:
        raise ValueError(f"{teacher_path} is distilled for {tcfg.sampling_steps} steps")
    student = type(teacher)(type(tcfg).from_dict({**tcfg.to_dict(), "base": base}))
    buffers = dict(teacher.named_buffers())
    for name, buf in student.named_buffers():
        buf.copy_(buffers[name])
    return student


def distillation_card(
    teacher_path: Path, student: nn.Module, grid: torch.Tensor, history: list, **extra
) -> dict:
    """The JSON card's fields every distilled checkpoint has (the training run's, the
    teacher's), then `extra`."""
    teacher_card = json.loads(teacher_path.with_suffix(".json").read_text())
    return {
        "teacher": teacher_path.name,
        "teacher_commit": teacher_card.get("commit"),
        "sampling_steps": student.config.sampling_steps,
        "grid": grid.tolist(),
        "steps": history[-1]["step"],
        "train_seconds": history[-1]["seconds"],
        "final_loss": history[-1]["loss"],
        "parameters": sum(p.numel() for p in student.parameters()),
        **extra,
    }


def save_student(
    out: Path,
    kind: str,
    student: nn.Module,
    weights: dict,
    teacher_path: Path,
    grid: torch.Tensor,
    history: list,
    title: str,
    extra: dict | None = None,
    **card_fields,
) -> dict:
    """A distilled student written as every checkpoint is: its loss curve, its card
    (`distillation_card` + `card_fields`), the weights (with the teacher's `extra`, a box MLP
    say) and the history beside it; returns the card."""
    png = loss_png(history, out.with_suffix(".loss.png"), title)
    card = distillation_card(teacher_path, student, grid, history, **card_fields)
    card["loss_png"] = png.name
    save_checkpoint(out, kind, student.config.to_dict(), weights, extra or {}, card)
    out.with_suffix(".history.json").write_text(json.dumps(history))
    return card
