"""Train the Stage 2 full-body denoiser on captured motion windows.

Condition: the key joints of the captured motion (plus noise augmentation, so that the model
tolerates Stage 1's imperfect trajectories: per sample sigma ~ U(0, 3 cm) on positions, 2 sigma
on the 6D entries) with a per-joint availability mask drawn from the tasks' key-joint sets
(reach 35%, climb/contact 25%, sit 15%, all five 15%, a random subset 10%). The branch is off
with p = 0.15: the base then learns the unconditional prior used by the single-stage baseline.

Loss: x_0 MSE on normalized features + lambda_fk * mean squared FK joint-position error (m^2,
divided by (10 cm)^2) + lambda_key * the same error on the given key joints only, which is
what makes FK of the output land on the key joints.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import torch

from models.data.build import MotionData
from models.data.windows import WindowSampler, feature_stats
from models.diffusion.schedule import cosine_schedule
from models.kinematics import fk
from models.rotations import sixd_to_matrix
from models.stage1.keyjoints import joint_ids, key_joint_features
from models.stage2.model import MotionDenoiser, Stage2Config, motion_tensor, split_motion
from models.tasks import ALL_KEY_JOINTS, TASK_KEY_JOINTS
from models.training import (
    CHECKPOINT_DIR,
    load_checkpoint,
    loss_png,
    save_checkpoint,
    train_loop,
)

LAMBDA_FK = 0.1
LAMBDA_KEY = 1.0  # extra weight on the FK error of the given (masked-in) key joints
P_NO_CONTROL = 0.15
KEY_IDS = joint_ids(ALL_KEY_JOINTS)
MASK_SETS = [
    (0.35, TASK_KEY_JOINTS["reach"]),
    (0.25, TASK_KEY_JOINTS["climb"]),
    (0.15, TASK_KEY_JOINTS["sit"]),
    (0.15, ALL_KEY_JOINTS),
]


def joint_masks(b: int, gen: torch.Generator) -> torch.Tensor:
    """(B, 5) availability masks over ALL_KEY_JOINTS."""
    out = torch.zeros(b, len(ALL_KEY_JOINTS))
    u = torch.rand(b, generator=gen)
    lo = 0.0
    for p, names in MASK_SETS:
        sel = (u >= lo) & (u < lo + p)
        for n in names:
            out[sel, ALL_KEY_JOINTS.index(n)] = 1.0
        lo += p
    rest = u >= lo
    out[rest] = (torch.rand(int(rest.sum()), len(ALL_KEY_JOINTS), generator=gen) < 0.5).float()
    return out


def augment(feats: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
    sigma = 0.03 * torch.rand(feats.shape[0], 1, 1, 1, generator=gen)
    noise = torch.randn(feats.shape, generator=gen) * sigma
    noise[..., 3:] *= 2.0
    return feats + noise


@dataclass
class Batch:
    """One training batch: the sampler's windows `b`, their offsets (B, 1, 22, 3), FK joint
    positions (B, N, 22, 3), the augmented key-joint condition (B, N, 5, 9), its mask (B, 5)
    and x_0 (B, D, N) normalized by `model`."""

    b: dict
    offsets: torch.Tensor
    pos: torch.Tensor
    feats: torch.Tensor
    mask: torch.Tensor
    x0: torch.Tensor


def training_batch(
    model: MotionDenoiser, sampler: WindowSampler, batch: int, gen: torch.Generator
) -> Batch:
    """A batch drawn as the module docstring says (shared by the training and the
    distillations, `models/stage2/distill.py`)."""
    b = sampler.sample(batch, gen)
    offsets = b["offsets"][:, None]
    pos, grot = fk(sixd_to_matrix(b["rot6d"]), b["root"], offsets)
    feats = augment(key_joint_features(pos, grot, ALL_KEY_JOINTS), gen)
    mask = joint_masks(batch, gen)
    con = b["contacts"] if model.config.contacts else None
    x0 = model.normalize(motion_tensor(b["rot6d"], b["root"], con))
    return Batch(b, offsets, pos, feats, mask, x0)


def train_stage2(
    data: MotionData,
    max_minutes: float = 70.0,
    max_steps: int = 30000,
    batch: int = 32,
    seed: int = 0,
    out: Path | None = None,
    resume: Path | None = None,
    contacts: bool = True,
    lambda_key: float = LAMBDA_KEY,
    log=print,
) -> dict:
    torch.manual_seed(seed)
    cfg = Stage2Config(contacts=contacts)
    model = MotionDenoiser(cfg)
    stats = feature_stats(data, "train")
    groups = ("rot6d", "root", "contacts") if contacts else ("rot6d", "root")
    model.mean.copy_(torch.cat([stats[g]["mean"] for g in groups]))
    model.std.copy_(torch.cat([stats[g]["std"] for g in groups]).clamp_min(1e-2))
    sampler = WindowSampler(data, "train", mirror_prob=0.5)
    gen = torch.Generator().manual_seed(seed)
    # key-joint statistics from a few batches
    with torch.no_grad():
        ks = []
        for _ in range(8):
            b = sampler.sample(128, gen)
            pos, grot = fk(sixd_to_matrix(b["rot6d"]), b["root"], b["offsets"][:, None])
            ks.append(key_joint_features(pos, grot, ALL_KEY_JOINTS).flatten(-2).reshape(-1, 45))
        k = torch.cat(ks)
        model.key_mean.copy_(k.mean(0))
        model.key_std.copy_(k.std(0).clamp_min(1e-2))
    previous: list[dict] = []
    if resume is not None:  # continue from a checkpoint's (EMA) weights; a new optimizer
        ck = load_checkpoint(resume)
        model.load_state_dict(ck["state_dict"])
        card_path = resume.with_suffix(".json")
        if card_path.exists():
            previous = json.loads(card_path.read_text()).get("runs", [])
            if not previous:
                old = json.loads(card_path.read_text())
                previous = [
                    {k: old[k] for k in ("steps", "train_seconds", "command", "commit") if k in old}
                ]
        log(f"resumed from {resume} ({sum(r.get('steps', 0) for r in previous)} steps)")
    sched = cosine_schedule(cfg.diffusion_steps)
    log(f"stage2 model: {sum(p.numel() for p in model.parameters()) / 1e6:.2f} M parameters")

    def loss_fn(step: int):
        tb = training_batch(model, sampler, batch, gen)
        b, offsets, pos, feats, mask, x0 = tb.b, tb.offsets, tb.pos, tb.feats, tb.mask, tb.x0
        t = torch.randint(0, cfg.diffusion_steps, (batch,), generator=gen)
        noise = torch.randn(x0.shape, generator=gen)
        x_t = sched.q_sample(x0, t, noise).float()
        scale = (torch.rand(batch, generator=gen) >= P_NO_CONTROL).float()
        pred = model(x_t, t, b["shape"], model.hint(feats, mask), scale)
        mse = (pred - x0).square().mean()
        rot6d, root, _ = split_motion(model.denormalize(pred))
        p_hat, _ = fk(sixd_to_matrix(rot6d), root, offsets)
        err = (p_hat - pos).square().sum(-1)  # (B, N, 22)
        l_fk = err.mean() / 0.01
        key = err[:, :, KEY_IDS] * mask[:, None, :]
        l_key = key.sum((1, 2)).div(mask.sum(1).clamp_min(1) * err.shape[1]).mean() / 0.01
        loss = mse + LAMBDA_FK * l_fk + lambda_key * l_key
        return loss, {
            "mse": float(mse.detach()),
            "fk": float(l_fk.detach()),
            "key": float(l_key.detach()),
        }

    lr = 3e-4 if resume is None else 1.5e-4
    ema, history = train_loop(model, loss_fn, max_steps, max_minutes, lr=lr, log=log)
    out = out or CHECKPOINT_DIR / "stage2.pt"
    png = loss_png(history, out.with_suffix(".loss.png"), "Stage 2 training loss")
    card = {
        "data_key": data.key,
        "windows": len(sampler),
        "steps": history[-1]["step"],
        "train_seconds": history[-1]["seconds"],
        "final_loss": history[-1]["loss"],
        "batch": batch,
        "seed": seed,
        "loss_png": png.name,
        "lambda_fk": LAMBDA_FK,
        "lambda_key": lambda_key,
        "contacts": contacts,
        "parameters": sum(p.numel() for p in model.parameters()),
        "runs": [
            *previous,
            {
                "steps": history[-1]["step"],
                "train_seconds": history[-1]["seconds"],
                "resumed": resume is not None,
            },
        ],
        "total_steps": sum(r.get("steps", 0) for r in previous) + history[-1]["step"],
    }
    if resume is not None:
        old_hist = out.with_suffix(".history.json")
        if old_hist.exists():
            prev = json.loads(old_hist.read_text())
            base_step, base_s = prev[-1]["step"], prev[-1]["seconds"]
            history = prev + [
                {**h, "step": h["step"] + base_step, "seconds": h["seconds"] + base_s}
                for h in history
            ]
            png = loss_png(history, out.with_suffix(".loss.png"), "Stage 2 training loss")
    save_checkpoint(out, "stage2", cfg.to_dict(), ema.model.state_dict(), {}, card)
    out.with_suffix(".history.json").write_text(json.dumps(history))
    return card
