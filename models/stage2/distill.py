"""Progressive distillation of the Stage 2 denoiser to half the DDIM steps of its teacher's
grid (Salimans & Ho 2022, Alg. 2, x_0 form: `models/diffusion/distillation.py`).

The student starts as a copy of the teacher (`stage2.pt`) and learns, on its own K-step DDIM
grid, to make in one step the move the teacher makes in two, for a captured training window
noised to the grid's timestep. The conditions are drawn as in `models.stage2.train` (the
window's key joints with its noise augmentation and a task's availability mask), with the
ControlNet branch always on (the student serves the two-stage pipeline; the single-stage
baseline keeps the teacher). Both teacher steps, and the student's x_0 in the loss, get what
`Stage2Sampler` imputes: the root translation from the pelvis key joint where it is given, and
the start frame (rotations and root). Loss: MSE of the student's x_0 to the target on
normalized features. The checkpoint's config records `sampling_steps = K`: the student is only
meant for that grid (`Stage2Sampler` refuses another).

`distill_width`: knowledge distillation into a narrower U-Net at any steps (the student learns
the teacher's x_0; `goalmotion train stage2-narrow`; measured and not used: docs/performance.md).
"""

from __future__ import annotations

from pathlib import Path

import torch

from models.data.build import MotionData
from models.data.windows import WindowSampler
from models.diffusion.distillation import (
    narrow_student_of,
    save_student,
    student_grid,
    student_of,
    two_step_target,
)
from models.diffusion.schedule import cosine_schedule
from models.kinematics import fk
from models.rotations import sixd_to_matrix
from models.stage2.checkpoint import load_stage2
from models.stage2.model import ROOT_SLICE, ROT_CH, MotionDenoiser, split_motion
from models.stage2.train import LAMBDA_FK, P_NO_CONTROL, training_batch
from models.tasks import ALL_KEY_JOINTS
from models.training import train_loop

PELVIS = ALL_KEY_JOINTS.index("pelvis")


def impute(
    pred: torch.Tensor, x0: torch.Tensor, root_known: torch.Tensor, has_pelvis: torch.Tensor
) -> torch.Tensor:
    """pred (B, D, N) with the root channels from `root_known` (B, 3, N) where `has_pelvis`
    (B,) and frame 0's rotations and root from x0 (the start pose), as the sampler does."""
    out = pred.clone()
    out[:, ROOT_SLICE] = torch.where(has_pelvis[:, None, None], root_known, pred[:, ROOT_SLICE])
    out[:, : ROT_CH + 3, 0] = x0[:, : ROT_CH + 3, 0]
    return out


def known_root(model: MotionDenoiser, feats: torch.Tensor) -> torch.Tensor:
    """(B, 3, N) the root channels the sampler imputes from the pelvis key joint of `feats`
    (B, N, 5, 9), normalized as `model` normalizes the root."""
    return ((feats[:, :, PELVIS, :3] - model.mean[ROOT_SLICE]) / model.std[ROOT_SLICE]).transpose(
        1, 2
    )


def distill_stage2(
    data: MotionData,
    teacher_path: Path,
    student_steps: int = 4,
    max_minutes: float = 60.0,
    max_steps: int = 30000,
    batch: int = 32,
    seed: int = 0,
    lr: float = 1e-4,
    out: Path | None = None,
    log=print,
) -> dict:
    torch.manual_seed(seed)
    teacher = load_stage2(teacher_path)
    student = student_of(teacher, teacher_path, student_steps)
    cfg = student.config
    sampler = WindowSampler(data, "train", mirror_prob=0.5)
    sched = cosine_schedule(cfg.diffusion_steps)
    grid = student_grid(sched, student_steps)
    gen = torch.Generator().manual_seed(seed)
    log(f"distilling {teacher_path.name} to {student_steps} DDIM steps: grid {grid.tolist()}")

    def loss_fn(step: int):
        tb = training_batch(student, sampler, batch, gen)
        feats, mask, x0 = tb.feats, tb.mask, tb.x0
        k = torch.randint(0, student_steps, (batch,), generator=gen)
        t, t_next = grid[k], grid[k + 1]
        x_t = sched.q_sample(x0, t, torch.randn(x0.shape, generator=gen)).float()
        shape, hint = tb.b["shape"], student.hint(feats, mask)
        root_known = known_root(student, feats)
        has_pelvis = mask[:, PELVIS] > 0

        def denoise(x: torch.Tensor, tt: torch.Tensor) -> torch.Tensor:
            return impute(teacher(x, tt, shape, hint), x0, root_known, has_pelvis)

        target = two_step_target(denoise, sched, x_t, t, t_next)
        pred = impute(student(x_t, t, shape, hint), x0, root_known, has_pelvis)
        loss = (pred - target).square().mean()
        return loss, {"to_data": float((pred - x0).square().mean().detach())}

    ema, history = train_loop(student, loss_fn, max_steps, max_minutes, lr=lr, log=log)
    out = out or teacher_path.with_name(f"{teacher_path.stem}_ddim{student_steps}.pt")
    return save_student(
        out,
        "stage2",
        student,
        ema.model.state_dict(),
        teacher_path,
        grid,
        history,
        "Stage 2 distillation",
        data_key=data.key,
        windows=len(sampler),
        batch=batch,
        seed=seed,
        lr=lr,
    )


def distill_width(
    data: MotionData,
    teacher_path: Path,
    base: int = 24,
    grid_steps: int = 10,
    p_grid: float = 0.5,
    max_minutes: float = 60.0,
    max_steps: int = 30000,
    batch: int = 32,
    seed: int = 0,
    lr: float = 3e-4,
    out: Path | None = None,
    log=print,
) -> dict:
    """Knowledge distillation of the Stage 2 teacher into a U-Net of base width `base` (any
    steps). The student sees what the teacher sees (a captured window noised to t, the
    conditions of `models.stage2.train`: augmented key joints, a task's mask, the branch off
    with P_NO_CONTROL) and learns the teacher's x_0, both with what the sampler imputes (MSE on
    normalized features + LAMBDA_FK x the FK joint-position error to the teacher's pose, as
    the teacher's own training weighs it). t is one of the `grid_steps`-step DDIM grid's
    timesteps (the default sampling) with probability `p_grid`, else uniform."""
    torch.manual_seed(seed)
    teacher = load_stage2(teacher_path)
    student = narrow_student_of(teacher, teacher_path, base)
    cfg = student.config
    sampler = WindowSampler(data, "train", mirror_prob=0.5)
    sched = cosine_schedule(cfg.diffusion_steps)
    grid = student_grid(sched, grid_steps)[:-1]
    gen = torch.Generator().manual_seed(seed)
    log(f"distilling {teacher_path.name} (base {teacher.config.base}) into base {base}")

    def pose(model: MotionDenoiser, x: torch.Tensor, offsets: torch.Tensor) -> torch.Tensor:
        rot6d, root, _ = split_motion(model.denormalize(x))
        return fk(sixd_to_matrix(rot6d), root, offsets)[0]

    def loss_fn(step: int):
        tb = training_batch(student, sampler, batch, gen)
        offsets, feats, mask, x0 = tb.offsets, tb.feats, tb.mask, tb.x0
        t = torch.randint(0, cfg.diffusion_steps, (batch,), generator=gen)
        on_grid = torch.rand(batch, generator=gen) < p_grid
        t = torch.where(on_grid, grid[torch.randint(len(grid), (batch,), generator=gen)], t)
        x_t = sched.q_sample(x0, t, torch.randn(x0.shape, generator=gen)).float()
        scale = (torch.rand(batch, generator=gen) >= P_NO_CONTROL).float()
        root_known = known_root(student, feats)
        has_pelvis = (mask[:, PELVIS] > 0) & (scale > 0)
        shape = tb.b["shape"]
        with torch.no_grad():
            target = teacher(x_t, t, shape, teacher.hint(feats, mask), scale)
            target = impute(target, x0, root_known, has_pelvis)
            p_target = pose(teacher, target, offsets)
        pred = student(x_t, t, shape, student.hint(feats, mask), scale)
        pred = impute(pred, x0, root_known, has_pelvis)
        mse = (pred - target).square().mean()
        l_fk = (pose(student, pred, offsets) - p_target).square().sum(-1).mean() / 0.01
        return mse + LAMBDA_FK * l_fk, {
            "mse": float(mse.detach()),
            "fk": float(l_fk.detach()),
            "to_data": float((pred - x0).square().mean().detach()),
        }

    ema, history = train_loop(student, loss_fn, max_steps, max_minutes, lr=lr, log=log)
    out = out or teacher_path.with_name(f"{teacher_path.stem}_base{base}.pt")
    return save_student(
        out,
        "stage2",
        student,
        ema.model.state_dict(),
        teacher_path,
        grid,
        history,
        f"Stage 2 base {base}",
        base=base,
        p_grid=p_grid,
        data_key=data.key,
        windows=len(sampler),
        batch=batch,
        seed=seed,
        lr=lr,
    )
