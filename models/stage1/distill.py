"""Progressive distillation of a Stage 1 denoiser to half its DDIM steps (Salimans & Ho 2022,
"Progressive Distillation for Fast Sampling of Diffusion Models", Alg. 2, x_0 form).

The student starts as a copy of the teacher and learns, on the student's own DDIM grid
t_0 > ... > t_{K-1} = 0 (`make_scheduler("ddim", schedule, K).timesteps`), to make in one
deterministic DDIM step the move the teacher makes in two. For a training window x_0, a grid
timestep t with successor t'' and the midpoint t' = (t + t'') / 2:

  x_t    = sqrt(abar_t) x_0 + sqrt(1 - abar_t) eps                    (q_sample, eq. 4 of DDPM)
  x_t'   = DDIM(x_t,  T(x_t, t),   t -> t')                           (teacher, DDIM eq. 12)
  x_t''  = DDIM(x_t', T(x_t', t'), t' -> t'')                         (teacher)
  target = (x_t'' - r x_t) / (sqrt(abar_t'') - r sqrt(abar_t)),  r = sigma_t'' / sigma_t

so that DDIM(x_t, target, t -> t'') = x_t'' (the x~ of their Alg. 2); on the last
grid step (t = 0, successor none) the target is the teacher's own x_0. Both teacher steps get
the start frame imputed, as the sampler does. Conditions (start, goals, the suggestive-path
hint and its dropout) are drawn as in `models.stage1.train`. Loss: MSE of the student's x_0
to the target on normalized features. The checkpoint's config records `sampling_steps = K`:
the student is only meant for that grid (`Stage1Sampler` samples it there).
"""

from __future__ import annotations

import json
from pathlib import Path

import torch

from models.body.model import BodyModel
from models.data.build import MotionData
from models.diffusion import make_scheduler
from models.diffusion.schedule import NoiseSchedule, cosine_schedule
from models.stage1.checkpoint import load_stage1
from models.stage1.model import KeyJointDenoiser, Stage1Config
from models.stage1.train import TrainingSet, conditions, training_set
from models.training import load_checkpoint, loss_png, save_checkpoint, train_loop


def ddim_move(
    sched: NoiseSchedule, x_t: torch.Tensor, x0: torch.Tensor, t: torch.Tensor, t_to: torch.Tensor
) -> torch.Tensor:
    """Deterministic DDIM from x_t at per-sample t to t_to (-1: the clean end), eq. 12 with
    eta = 0."""
    a_to = sched.abar(t_to).float().view(-1, 1, 1)
    return a_to.sqrt() * x0 + (1 - a_to).sqrt() * sched.eps_from_x0(x_t, x0, t)


def two_step_target(
    teacher: KeyJointDenoiser,
    sched: NoiseSchedule,
    x_t: torch.Tensor,
    t: torch.Tensor,
    t_next: torch.Tensor,
    x0: torch.Tensor,
    mask: torch.Tensor,
    shape: torch.Tensor,
    hint: torch.Tensor | None,
    scale: torch.Tensor | None,
) -> torch.Tensor:
    """The x_0 a one-step student must predict at t to land where two teacher steps land
    (module docstring). `t_next` = -1 marks the last step (the target: the teacher's x_0)."""
    start = mask[..., :1]  # 1 where the start frame is given (every channel), else 0

    def denoise(x: torch.Tensor, tt: torch.Tensor) -> torch.Tensor:
        pred = teacher(x, tt, x0, mask, shape, hint, scale)
        return torch.cat([start * x0[..., :1] + (1 - start) * pred[..., :1], pred[..., 1:]], -1)

    with torch.no_grad():
        first = denoise(x_t, t)
        last = t_next < 0
        t_mid = torch.where(last, t, (t + t_next) // 2)
        x_mid = ddim_move(sched, x_t, first, t, t_mid)
        second = denoise(x_mid, t_mid)
        x_end = ddim_move(sched, x_mid, second, t_mid, t_next)
        a = sched.abar(t).float().view(-1, 1, 1)
        a_end = sched.abar(t_next).float().view(-1, 1, 1)
        r = ((1 - a_end) / (1 - a)).sqrt()
        target = (x_end - r * x_t) / (a_end.sqrt() - r * a.sqrt())
        return torch.where(last.view(-1, 1, 1), first, target)


def distill_stage1(
    data: MotionData,
    body: BodyModel,
    cache_dir: Path,
    teacher_path: Path,
    student_steps: int = 8,
    max_minutes: float = 60.0,
    max_steps: int = 30000,
    batch: int = 32,
    seed: int = 0,
    lr: float = 1e-4,
    out: Path | None = None,
    log=print,
) -> dict:
    torch.manual_seed(seed)
    teacher, _ = load_stage1(teacher_path)
    teacher.eval()
    for p in teacher.parameters():
        p.requires_grad_(False)
    tcfg = teacher.config
    if tcfg.sampling_steps:
        raise ValueError(f"{teacher_path} is itself distilled ({tcfg.sampling_steps} steps)")
    cfg = Stage1Config.from_dict({**tcfg.to_dict(), "sampling_steps": student_steps})
    student = KeyJointDenoiser(cfg)
    student.load_state_dict(teacher.state_dict())
    ts: TrainingSet = training_set(data, body, cache_dir, cfg, log=log)
    sched = cosine_schedule(cfg.diffusion_steps)
    grid = torch.tensor([*make_scheduler("ddim", sched, student_steps).timesteps, -1])
    gen = torch.Generator().manual_seed(seed)
    log(f"distilling {teacher_path.name} to {student_steps} DDIM steps: grid {grid.tolist()}")

    def loss_fn(step: int):
        idx = torch.randint(len(ts), (batch,), generator=gen)
        x0 = student.normalize(ts.feats[idx])
        k = torch.randint(0, student_steps, (batch,), generator=gen)
        t, t_next = grid[k], grid[k + 1]
        noise = torch.randn(x0.shape, generator=gen)
        x_t = sched.q_sample(x0, t, noise).float()
        mask, hint, scale = conditions(student, ts, idx, gen)
        shape = ts.shape[idx]
        target = two_step_target(teacher, sched, x_t, t, t_next, x0, mask, shape, hint, scale)
        pred = student(x_t, t, x0, mask, shape, hint, scale)
        loss = (pred - target).square().mean()
        return loss, {"to_data": float((pred - x0).square().mean().detach())}

    ema, history = train_loop(student, loss_fn, max_steps, max_minutes, lr=lr, log=log)
    out = out or teacher_path.with_name(f"{teacher_path.stem}_ddim{student_steps}.pt")
    png = loss_png(history, out.with_suffix(".loss.png"), f"Stage 1 ({cfg.task}) distillation")
    teacher_card = json.loads(teacher_path.with_suffix(".json").read_text())
    card = {
        "task": cfg.task,
        "data_key": data.key,
        "episodes": len(ts),
        "teacher": teacher_path.name,
        "teacher_commit": teacher_card.get("commit"),
        "sampling_steps": student_steps,
        "grid": grid.tolist(),
        "steps": history[-1]["step"],
        "train_seconds": history[-1]["seconds"],
        "final_loss": history[-1]["loss"],
        "batch": batch,
        "seed": seed,
        "lr": lr,
        "loss_png": png.name,
        "parameters": sum(p.numel() for p in student.parameters()),
        "box_mlp": teacher_card.get("box_mlp"),
    }
    extra = load_checkpoint(teacher_path)["extra"]  # the teacher's box MLP, unchanged
    save_checkpoint(out, "stage1", cfg.to_dict(), ema.model.state_dict(), extra, card)
    out.with_suffix(".history.json").write_text(json.dumps(history))
    return card
