"""Stage 1 for the tasks trained on plain motion windows (no clutter episodes): climb and sit.

**climb** (paper Task 2) shares its key joints with contact (both wrists, both feet: DESIGN.md),
so its model starts from the trained contact model and is fine-tuned on every window of the
training split's climbing takes (`models.data.climb`, stride `CLIMB_STRIDE`, each also
mirrored): 10 takes, ~6 minutes of jungle-gym climbing, far too little to learn walking and
turning from, which the contact model already has. Conditions per sample, as the task asks at
sampling time: the start state (every feature at frame 0) with P_START, and the last frame's
four limb positions, all four with P_ALL_END, else a random non-empty subset. The box MLP is the
contact model's (same key joints, trained on all the data, climbs included).

**sit** (pelvis and both wrists) is trained from scratch on every training window (stride
`SIT_STRIDE`, grounded or not: the playground sits and crouches are the only lowering of the
pelvis the data has; it has no chair sitting), each also mirrored. Conditions: the start state
with P_START; at the last frame the pelvis with P_SIT_PELVIS and each wrist with P_SIT_WRIST;
with P_EXTRA one more key joint at a random frame. Its box MLP is trained as in
`models.stage1.train`.

No path branch for either (neither has a path joint). Loss as in `models.stage1.train`: x_0 MSE
on normalized features, t uniform over the cosine schedule's steps.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from models.body.model import BodyModel
from models.data.build import MotionData
from models.data.climb import climb_window_index
from models.data.windows import WindowSampler, window_index
from models.diffusion.schedule import cosine_schedule
from models.kinematics import fk
from models.rotations import sixd_to_matrix
from models.stage1.boxmlp import train_box_mlp
from models.stage1.keyjoints import key_joint_features
from models.stage1.model import KeyJointDenoiser, Stage1Config
from models.training import (
    CHECKPOINT_DIR,
    load_checkpoint,
    loss_png,
    save_checkpoint,
    train_loop,
)

CLIMB_STRIDE = 3
SIT_STRIDE = 2
P_START, P_ALL_END = 0.9, 0.8
P_SIT_PELVIS, P_SIT_WRIST, P_EXTRA = 0.9, 0.6, 0.2


def window_features(
    data: MotionData, split: str, joints: tuple[str, ...], index: np.ndarray
) -> dict:
    """Key-joint features (E, N, K, 9) and shapes (E, 10) of the windows `index` ((W, 2) clip,
    start frame), each twice (as captured and mirrored), canonical frame."""
    sampler = WindowSampler(data, split, mirror_prob=0.0)
    sampler.index = index
    feats, shapes = [], []
    for mirrored in (0.0, 1.0):
        sampler.mirror_prob = mirrored
        for s in range(0, len(sampler), 256):
            b = sampler.batch(np.arange(s, min(s + 256, len(sampler))))
            pos, grot = fk(sixd_to_matrix(b["rot6d"]), b["root"], b["offsets"][:, None])
            feats.append(key_joint_features(pos, grot, joints))
            shapes.append(b["shape"])
    return {"features": torch.cat(feats).float(), "shape": torch.cat(shapes).float()}


def climb_masks(b: int, n: int, k: int, gen: torch.Generator) -> torch.Tensor:
    """(B, C, N) mask: the start state with P_START; the last frame's limb positions, all of
    them with P_ALL_END, else a random non-empty subset."""
    mask = torch.zeros(b, n, k, 9)
    mask[torch.rand(b, generator=gen) < P_START, 0] = 1.0
    for i in range(b):
        if float(torch.rand(1, generator=gen)) < P_ALL_END:
            mask[i, n - 1, :, :3] = 1.0
        else:
            sub = torch.rand(k, generator=gen) < 0.5
            sub[int(torch.randint(0, k, (1,), generator=gen))] = True
            mask[i, n - 1, sub, :3] = 1.0
    return mask.flatten(-2).transpose(1, 2)


def sit_masks(b: int, n: int, k: int, gen: torch.Generator) -> torch.Tensor:
    """(B, C, N) mask for sit (pelvis first among its key joints): module doc."""
    mask = torch.zeros(b, n, k, 9)
    mask[torch.rand(b, generator=gen) < P_START, 0] = 1.0
    mask[torch.rand(b, generator=gen) < P_SIT_PELVIS, n - 1, 0, :3] = 1.0
    for j in range(1, k):
        mask[torch.rand(b, generator=gen) < P_SIT_WRIST, n - 1, j, :3] = 1.0
    for i in torch.where(torch.rand(b, generator=gen) < P_EXTRA)[0].tolist():
        f = int(torch.randint(1, n, (1,), generator=gen))
        mask[i, f, int(torch.randint(0, k, (1,), generator=gen)), :3] = 1.0
    return mask.flatten(-2).transpose(1, 2)


def _fit(
    model: KeyJointDenoiser,
    feats: torch.Tensor,
    shape: torch.Tensor,
    masks: Callable[[int, int, int, torch.Generator], torch.Tensor],
    max_minutes: float,
    max_steps: int,
    batch: int,
    seed: int,
    lr: float,
    log,
):
    cfg = model.config
    sched = cosine_schedule(cfg.diffusion_steps)
    gen = torch.Generator().manual_seed(seed)
    n, k = cfg.frames, len(cfg.joints)

    def loss_fn(step: int):
        idx = torch.randint(len(feats), (batch,), generator=gen)
        x0 = model.normalize(feats[idx])
        t = torch.randint(0, cfg.diffusion_steps, (batch,), generator=gen)
        noise = torch.randn(x0.shape, generator=gen)
        x_t = sched.q_sample(x0, t, noise).float()
        pred = model(x_t, t, x0, masks(batch, n, k, gen), shape[idx], None, None)
        return (pred - x0).square().mean(), {}

    return train_loop(model, loss_fn, max_steps, max_minutes, lr=lr, log=log)


def _save(out: Path, model, ema, history, extra: dict, card: dict, title: str) -> dict:
    png = loss_png(history, out.with_suffix(".loss.png"), title)
    card = {
        **card,
        "steps": history[-1]["step"],
        "train_seconds": history[-1]["seconds"],
        "final_loss": history[-1]["loss"],
        "loss_png": png.name,
        "path_branch": False,
        "parameters": sum(p.numel() for p in model.parameters()),
    }
    save_checkpoint(out, "stage1", model.config.to_dict(), ema.model.state_dict(), extra, card)
    (out.with_suffix(".history.json")).write_text(json.dumps(history))
    return card


def train_stage1_climb(
    data: MotionData,
    init: Path,
    max_minutes: float = 25.0,
    max_steps: int = 30000,
    batch: int = 32,
    seed: int = 0,
    lr: float = 2e-4,
    out: Path | None = None,
    log=print,
) -> dict:
    torch.manual_seed(seed)
    ck = load_checkpoint(init)
    cfg = Stage1Config.from_dict({**ck["config"], "task": "climb"})
    if cfg.joints != Stage1Config.from_dict(ck["config"]).joints:
        raise ValueError(f"{init} has other key joints than the climb task")
    model = KeyJointDenoiser(cfg)
    model.load_state_dict(ck["state_dict"])
    t0 = time.perf_counter()
    ds = window_features(data, "train", cfg.joints, climb_window_index(data, "train", CLIMB_STRIDE))
    log(
        f"climb windows: {len(ds['features'])} (mirrored included)"
        f" in {time.perf_counter() - t0:.1f} s"
    )
    ema, history = _fit(
        model,
        ds["features"],
        ds["shape"],
        climb_masks,
        max_minutes,
        max_steps,
        batch,
        seed,
        lr,
        log,
    )
    init_card = init.with_suffix(".json")
    card = {
        "task": "climb",
        "data_key": data.key,
        "init": init.name,
        "init_steps": json.loads(init_card.read_text()).get("steps")
        if init_card.exists()
        else None,
        "windows": len(ds["features"]),
        "windows_of": f"training split climbing takes, stride {CLIMB_STRIDE}, x2 mirrored",
        "batch": batch,
        "seed": seed,
        "lr": lr,
        "box_mlp": "the contact model's",
    }
    out = out or CHECKPOINT_DIR / "stage1_climb.pt"
    return _save(out, model, ema, history, ck["extra"], card, "Stage 1 (climb) fine-tuning loss")


def train_stage1_sit(
    data: MotionData,
    body: BodyModel,
    max_minutes: float = 50.0,
    max_steps: int = 30000,
    batch: int = 32,
    seed: int = 0,
    lr: float = 3e-4,
    out: Path | None = None,
    log=print,
) -> dict:
    torch.manual_seed(seed)
    cfg = Stage1Config(task="sit")
    t0 = time.perf_counter()
    rows = window_index(data, "train", stride=SIT_STRIDE)
    ds = window_features(data, "train", cfg.joints, rows)
    feats, shape = ds["features"], ds["shape"]
    log(f"sit windows: {len(feats)} (mirrored included) in {time.perf_counter() - t0:.1f} s")
    model = KeyJointDenoiser(cfg)
    flat = feats.flatten(-2).reshape(-1, cfg.channels)
    model.mean.copy_(flat.mean(0))
    model.std.copy_(flat.std(0).clamp_min(1e-3))
    ema, history = _fit(
        model, feats, shape, sit_masks, max_minutes, max_steps, batch, seed, lr, log
    )
    boxes = train_box_mlp(data, body, cfg.joints, seed=seed, log=log)
    card = {
        "task": "sit",
        "data_key": data.key,
        "windows": len(feats),
        "windows_of": f"every training window, stride {SIT_STRIDE}, x2 mirrored",
        "batch": batch,
        "seed": seed,
        "lr": lr,
        "box_mlp": boxes["metrics"],
    }
    extra = {"box_mlp": boxes["state_dict"], "box_mlp_config": boxes["config"]}
    out = out or CHECKPOINT_DIR / "stage1_sit.pt"
    return _save(out, model, ema, history, extra, card, "Stage 1 (sit) training loss")
