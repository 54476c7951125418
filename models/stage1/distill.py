"""Progressive distillation of a Stage 1 denoiser to half its DDIM steps (Salimans & Ho 2022,
Alg. 2, x_0 form: `models/diffusion/distillation.py`).

The student starts as a copy of the teacher and learns, on the student's own DDIM grid
(`student_grid`), to make in one deterministic DDIM step the move the teacher makes in two
(`two_step_target`), for a training window x_0 noised to the grid's timestep t (q_sample,
eq. 4 of DDPM). Both teacher steps get the start frame imputed, as the sampler does.
Conditions (start, goals, the suggestive-path hint and its dropout) are drawn as in
`models.stage1.train`. Loss: MSE of the student's x_0 to the target on normalized features.
The checkpoint's config records `sampling_steps = K`: the student is only meant for that grid
(`Stage1Sampler` samples it there).

`distill_width`: knowledge distillation into a narrower U-Net at any steps (the student learns
the teacher's x_0; `goalmotion train stage1-narrow`; measured and not used: docs/performance.md).
"""

from __future__ import annotations

import json
from pathlib import Path

import torch

from models.body.model import BodyModel
from models.data.build import MotionData
from models.diffusion.distillation import (
    Denoise,
    narrow_student_of,
    save_student,
    student_grid,
    student_of,
    two_step_target,
)
from models.diffusion.schedule import cosine_schedule
from models.stage1.checkpoint import load_stage1
from models.stage1.episodes import GOAL_JOINT
from models.stage1.model import KeyJointDenoiser
from models.stage1.train import (
    P_NO_PATH,
    TrainingSet,
    conditions,
    goal_masks,
    training_set,
)
from models.training import load_checkpoint, train_loop


def imputing_teacher(
    teacher: KeyJointDenoiser,
    x0: torch.Tensor,
    mask: torch.Tensor,
    shape: torch.Tensor,
    hint: torch.Tensor | None,
    scale: torch.Tensor | None,
) -> Denoise:
    """The teacher's x_0 under these conditions, with the start frame imputed where it is
    given (`mask`'s first frame), as `Stage1Sampler` does."""
    start = mask[..., :1]  # 1 where the start frame is given (every channel), else 0

    def denoise(x: torch.Tensor, tt: torch.Tensor) -> torch.Tensor:
        pred = teacher(x, tt, x0, mask, shape, hint, scale)
        return torch.cat([start * x0[..., :1] + (1 - start) * pred[..., :1], pred[..., 1:]], -1)

    return denoise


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
    student = student_of(teacher.eval(), teacher_path, student_steps)
    cfg = student.config
    ts: TrainingSet = training_set(data, body, cache_dir, cfg, log=log)
    sched = cosine_schedule(cfg.diffusion_steps)
    grid = student_grid(sched, student_steps)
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
        denoise = imputing_teacher(teacher, x0, mask, shape, hint, scale)
        target = two_step_target(denoise, sched, x_t, t, t_next)
        pred = student(x_t, t, x0, mask, shape, hint, scale)
        loss = (pred - target).square().mean()
        return loss, {"to_data": float((pred - x0).square().mean().detach())}

    ema, history = train_loop(student, loss_fn, max_steps, max_minutes, lr=lr, log=log)
    out = out or teacher_path.with_name(f"{teacher_path.stem}_ddim{student_steps}.pt")
    return save_student(
        out,
        "stage1",
        student,
        ema.model.state_dict(),
        teacher_path,
        grid,
        history,
        f"Stage 1 ({cfg.task}) distillation",
        load_checkpoint(teacher_path)["extra"],  # the teacher's box MLP, unchanged
        task=cfg.task,
        data_key=data.key,
        episodes=len(ts),
        batch=batch,
        seed=seed,
        lr=lr,
        box_mlp=_box_mlp_card(teacher_path),
    )


def distill_width(
    data: MotionData,
    body: BodyModel,
    cache_dir: Path,
    teacher_path: Path,
    base: int = 16,
    grid_steps: int = 6,
    p_grid: float = 0.5,
    max_minutes: float = 60.0,
    max_steps: int = 30000,
    batch: int = 32,
    seed: int = 0,
    lr: float = 3e-4,
    out: Path | None = None,
    log=print,
) -> dict:
    """Knowledge distillation of a Stage 1 teacher into a U-Net of base width `base` (same
    steps: any DDIM / DDPM grid). The student sees what the teacher sees (a training window
    x_0 noised to t, q_sample of DDPM eq. 4; the conditions of `models.stage1.train`, each
    model's own path hint from the same jittered path) and learns the teacher's x_0 (MSE on
    normalized features), not the data's: a narrower network that follows a trained one
    inherits its behaviour instead of a fresh training run's (one command's runs differ by
    several real-scene points). t is one of the `grid_steps`-step DDIM grid's timesteps (the
    task's default sampling) with probability `p_grid`, else uniform over the schedule."""
    torch.manual_seed(seed)
    teacher, _ = load_stage1(teacher_path)
    student = narrow_student_of(teacher, teacher_path, base)
    cfg = student.config
    ts: TrainingSet = training_set(data, body, cache_dir, cfg, log=log)
    grid = student_grid(cosine_schedule(cfg.diffusion_steps), grid_steps)[:-1]
    gen = torch.Generator().manual_seed(seed)
    log(f"distilling {teacher_path.name} (base {teacher.config.base}) into base {base}")
    loss_fn = width_loss(teacher, student, ts, grid, batch, p_grid, gen)
    ema, history = train_loop(student, loss_fn, max_steps, max_minutes, lr=lr, log=log)
    out = out or teacher_path.with_name(f"{teacher_path.stem}_base{base}.pt")
    return save_student(
        out,
        "stage1",
        student,
        ema.model.state_dict(),
        teacher_path,
        grid,
        history,
        f"Stage 1 ({cfg.task}) base {base}",
        load_checkpoint(teacher_path)["extra"],  # the teacher's box MLP, unchanged
        base=base,
        p_grid=p_grid,
        task=cfg.task,
        data_key=data.key,
        episodes=len(ts),
        batch=batch,
        seed=seed,
        lr=lr,
        box_mlp=_box_mlp_card(teacher_path),
    )


def _box_mlp_card(teacher_path: Path) -> dict | None:
    """The teacher card's box MLP entry (a Stage 1 student keeps the teacher's box MLP)."""
    return json.loads(teacher_path.with_suffix(".json").read_text()).get("box_mlp")


def width_loss(
    teacher: KeyJointDenoiser,
    student: KeyJointDenoiser,
    ts: TrainingSet,
    grid: torch.Tensor,
    batch: int,
    p_grid: float,
    gen: torch.Generator,
):
    """`distill_width`'s loss for one step: (MSE of the student's x_0 to the teacher's, to
    the data's for the log)."""
    cfg = student.config
    sched = cosine_schedule(cfg.diffusion_steps)

    def loss_fn(step: int):
        idx = torch.randint(len(ts), (batch,), generator=gen)
        x0 = student.normalize(ts.feats[idx])
        t = torch.randint(0, cfg.diffusion_steps, (batch,), generator=gen)
        on_grid = torch.rand(batch, generator=gen) < p_grid
        t = torch.where(on_grid, grid[torch.randint(len(grid), (batch,), generator=gen)], t)
        x_t = sched.q_sample(x0, t, torch.randn(x0.shape, generator=gen)).float()
        shape = ts.shape[idx]
        mask = goal_masks(batch, cfg.frames, cfg.joints, GOAL_JOINT[cfg.task], gen)
        path = ts.path[idx] + 0.02 * torch.randn(ts.path[idx].shape, generator=gen)
        scale = (torch.rand(batch, generator=gen) >= P_NO_PATH).float()
        with torch.no_grad():
            target = teacher(x_t, t, x0, mask, shape, teacher.hint(path, ts.bps[idx]), scale)
        pred = student(x_t, t, x0, mask, shape, student.hint(path, ts.bps[idx]), scale)
        loss = (pred - target).square().mean()
        return loss, {"to_data": float((pred - x0).square().mean().detach())}

    return loss_fn
