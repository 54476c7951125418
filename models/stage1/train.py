"""Train the Stage 1 key-joint denoiser (and its box MLP) on clutter episodes.

Loss: || x_0 - D(x_t, t, known, mask, shape, hint) ||^2 on normalized features (the x_0
parameterization of the paper), t uniform over the 1000 cosine-schedule steps. Per sample:
the start state is given with p = 0.9, the goal (the task's goal joint at the last frame)
with p = 0.8, one extra goal (a random key joint's xyz at a random frame: intermediate goals)
with p = 0.3, and the suggestive-path branch is switched off with p = 0.25 (so the same
weights serve the "w/o feature" ablation, and requests that switch the feature off). The path
hint is jittered by N(0, 2 cm) per point so the model does not trust it blindly.
Windows: grounded ones only (see TRAIN_STRIDE).

A task without a path joint (contact: both wrists and both feet, DESIGN.md) trains on the
reach task's episodes (the same windows and clutter; their features hold every key joint) with
no path branch, and its goals are any of its joints at any frame: per sample 1-4 goals, each a
random key joint's xyz at a random frame (the last one with p = 0.5), given with p = 0.9.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import torch

from models.body.model import BodyModel
from models.data.build import MotionData
from models.diffusion.schedule import cosine_schedule
from models.stage1.boxmlp import train_box_mlp
from models.stage1.clutter import TRAIN_TYPES
from models.stage1.episodes import GOAL_JOINT, build_episodes
from models.stage1.model import KeyJointDenoiser, Stage1Config
from models.tasks import ALL_KEY_JOINTS
from models.training import CHECKPOINT_DIR, loss_png, save_checkpoint, train_loop

P_START, P_GOAL, P_EXTRA, P_NO_PATH = 0.9, 0.8, 0.3, 0.25
P_ANY_GOALS, P_LAST = 0.9, 0.5  # tasks without a path joint (contact)
# Training windows: every 5th frame, grounded only (a foot on the floor in >= 95% of frames,
# `models.data.support`): the playground climbs and "uneven terrain" walks stand on geometry
# the data does not have, and a model trained on them over a flat floor learns to float.
TRAIN_STRIDE = 5


def goal_masks(
    b: int, n: int, joints: tuple[str, ...], goal_joint: str, gen: torch.Generator
) -> torch.Tensor:
    """(B, C, N) float mask of the given entries for one training batch."""
    k = len(joints)
    mask = torch.zeros(b, n, k, 9)
    start = torch.rand(b, generator=gen) < P_START
    mask[start, 0] = 1.0
    goal = torch.rand(b, generator=gen) < P_GOAL
    mask[goal, n - 1, joints.index(goal_joint), :3] = 1.0
    extra = torch.where(torch.rand(b, generator=gen) < P_EXTRA)[0]
    if len(extra):
        f = torch.randint(1, n, (len(extra),), generator=gen)
        j = torch.randint(0, k, (len(extra),), generator=gen)
        mask[extra, f, j, :3] = 1.0
    return mask.flatten(-2).transpose(1, 2)


def any_goal_masks(b: int, n: int, k: int, gen: torch.Generator) -> torch.Tensor:
    """(B, C, N) mask for a task whose goals are any joint at any frame: the start with
    P_START, and with P_ANY_GOALS 1-4 goals (a joint's xyz at a frame, the last frame with
    P_LAST, else uniform over 1..n-1)."""
    mask = torch.zeros(b, n, k, 9)
    mask[torch.rand(b, generator=gen) < P_START, 0] = 1.0
    for i in torch.where(torch.rand(b, generator=gen) < P_ANY_GOALS)[0].tolist():
        for _ in range(int(torch.randint(1, 5, (1,), generator=gen))):
            last = float(torch.rand(1, generator=gen)) < P_LAST
            f = n - 1 if last else int(torch.randint(1, n, (1,), generator=gen))
            mask[i, f, int(torch.randint(0, k, (1,), generator=gen)), :3] = 1.0
    return mask.flatten(-2).transpose(1, 2)


@dataclass
class TrainingSet:
    """A task's training episodes as tensors: key-joint features (E, N, K, 9) of the task's
    joints, body shapes (E, 10), suggestive paths (E, N, 3) and their BPS features."""

    feats: torch.Tensor
    shape: torch.Tensor
    path: torch.Tensor
    bps: torch.Tensor
    path_task: bool

    def __len__(self) -> int:
        return self.feats.shape[0]


def training_set(
    data: MotionData,
    body: BodyModel,
    cache_dir: Path,
    cfg: Stage1Config,
    stride: int = TRAIN_STRIDE,
    grounded: bool = True,
    log=print,
) -> TrainingSet:
    t0 = time.perf_counter()
    path_task = cfg.task in GOAL_JOINT
    ep = build_episodes(
        data,
        body,
        "train",
        cfg.task if path_task else "reach",
        TRAIN_TYPES,
        draws=2,
        mirror=True,
        seed=0,
        cache_dir=cache_dir,
        stride=stride,
        grounded=grounded,
    )
    log(f"episodes: {len(ep)} in {time.perf_counter() - t0:.1f} s, planned {ep.planned.mean():.2%}")
    sel = [ALL_KEY_JOINTS.index(j) for j in cfg.joints]
    return TrainingSet(
        torch.from_numpy(ep.features[:, :, sel]),
        torch.from_numpy(ep.shape),
        torch.from_numpy(ep.path),
        torch.from_numpy(ep.bps),
        path_task,
    )


def conditions(
    model: KeyJointDenoiser, ts: TrainingSet, idx: torch.Tensor, gen: torch.Generator
) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor | None]:
    """One batch's given-entry mask (B, C, N), path hint and branch scale, drawn as the module
    docstring says."""
    cfg, b = model.config, len(idx)
    if not ts.path_task:
        return any_goal_masks(b, cfg.frames, len(cfg.joints), gen), None, None
    mask = goal_masks(b, cfg.frames, cfg.joints, GOAL_JOINT[cfg.task], gen)
    jitter = 0.02 * torch.randn(ts.path[idx].shape, generator=gen)
    hint = model.hint(ts.path[idx] + jitter, ts.bps[idx])
    scale = (torch.rand(b, generator=gen) >= P_NO_PATH).float()
    return mask, hint, scale


def train_stage1(
    data: MotionData,
    body: BodyModel,
    cache_dir: Path,
    task: str = "reach",
    max_minutes: float = 70.0,
    max_steps: int = 30000,
    batch: int = 32,
    seed: int = 0,
    out: Path | None = None,
    log=print,
    stride: int = TRAIN_STRIDE,
    grounded: bool = True,
    base: int = Stage1Config.base,
) -> dict:
    torch.manual_seed(seed)
    cfg = Stage1Config(task=task, base=base)
    ts = training_set(data, body, cache_dir, cfg, stride, grounded, log)
    path_task = ts.path_task
    model = KeyJointDenoiser(cfg)
    flat = ts.feats.flatten(-2).reshape(-1, cfg.channels)
    model.mean.copy_(flat.mean(0))
    model.std.copy_(flat.std(0).clamp_min(1e-3))
    sched = cosine_schedule(cfg.diffusion_steps)
    gen = torch.Generator().manual_seed(seed)
    log(f"stage1 model: {sum(p.numel() for p in model.parameters()) / 1e6:.2f} M parameters")

    def loss_fn(step: int):
        idx = torch.randint(len(ts), (batch,), generator=gen)
        x0 = model.normalize(ts.feats[idx])
        t = torch.randint(0, cfg.diffusion_steps, (batch,), generator=gen)
        noise = torch.randn(x0.shape, generator=gen)
        x_t = sched.q_sample(x0, t, noise).float()
        mask, hint, scale = conditions(model, ts, idx, gen)
        pred = model(x_t, t, x0, mask, ts.shape[idx], hint, scale)
        loss = (pred - x0).square().mean()
        return loss, {}

    ema, history = train_loop(model, loss_fn, max_steps, max_minutes, lr=3e-4, log=log)
    boxes = train_box_mlp(data, body, cfg.joints, seed=seed, log=log)
    out = out or CHECKPOINT_DIR / f"stage1_{task}.pt"
    png = loss_png(history, out.with_suffix(".loss.png"), f"Stage 1 ({task}) training loss")
    card = {
        "task": task,
        "data_key": data.key,
        "episodes": len(ts),
        "steps": history[-1]["step"],
        "train_seconds": history[-1]["seconds"],
        "final_loss": history[-1]["loss"],
        "batch": batch,
        "seed": seed,
        "loss_png": png.name,
        "windows": {"stride": stride, "grounded": grounded},
        "episodes_of": task if path_task else "reach",
        "path_branch": path_task,
        "parameters": sum(p.numel() for p in model.parameters()),
        "box_mlp": boxes["metrics"],
    }
    save_checkpoint(
        out,
        "stage1",
        cfg.to_dict(),
        ema.model.state_dict(),
        {"box_mlp": boxes["state_dict"], "box_mlp_config": boxes["config"]},
        card,
    )
    (out.with_suffix(".history.json")).write_text(json.dumps(history))
    return card
