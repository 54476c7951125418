"""Train the FID feature extractor (`models.fid.encoder`) on the training split's windows.

`goalmotion train motion-encoder`: every 120-frame crop of the training takes, mirrored half
the time, mean-squared reconstruction error of the normalised features; the held-out val
windows' error is logged and written to the card. Checkpoint: models/checkpoints/motion_encoder.pt.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import torch

from models.data.build import MotionData
from models.data.windows import WindowSampler
from models.fid.encoder import EncoderConfig, MotionAutoencoder, config_dict, motion_features
from models.settings import get_settings
from models.training import load_checkpoint, loss_png, save_checkpoint, train_loop

ENCODER_NAME = "motion_encoder.pt"
KIND = "motion_encoder"


def _features(sampler: WindowSampler, rows: np.ndarray) -> torch.Tensor:
    return motion_features(sampler.batch(rows)["positions"])


def train_motion_encoder(
    data: MotionData,
    minutes: float,
    steps: int,
    batch: int = 64,
    seed: int = 0,
    out: Path | None = None,
    log=print,
) -> dict:
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    train = WindowSampler(data, "train", stride=1, mirror_prob=0.5)  # every crop
    val = WindowSampler(data, "val", mirror_prob=0.0)
    model = MotionAutoencoder(EncoderConfig())
    chunks = [np.arange(i, min(i + 256, len(train))) for i in range(0, len(train), 256)]
    stats = torch.cat([_features(train, rows) for rows in chunks]).flatten(0, 1)
    model.mean.copy_(stats.mean(0))
    model.std.copy_(stats.std(0).clamp_min(1e-3))
    val_x = model.normalise(_features(val, np.arange(len(val))))

    def loss_fn(step: int):
        x = model.normalise(motion_features(train.sample(batch, gen)["positions"]))
        loss = torch.mean((model(x) - x) ** 2)
        return loss, {}

    t0 = time.perf_counter()
    ema, history = train_loop(model, loss_fn, steps, minutes, lr=1e-3, log=log)
    with torch.no_grad():
        val_loss = float(torch.mean((ema.model(val_x) - val_x) ** 2))
    log(f"val reconstruction mse {val_loss:.4f} ({len(val)} windows)")
    path = out or encoder_path()
    card = {
        "steps": history[-1]["step"],
        "seconds": round(time.perf_counter() - t0, 1),
        "train_windows": len(train),
        "val_windows": len(val),
        "final_loss": history[-1]["loss"],
        "val_mse": val_loss,
        "data_key": data.key,
    }
    save_checkpoint(path, KIND, config_dict(model.config), ema.model.state_dict(), {}, card)
    path.with_suffix(".history.json").write_text(json.dumps(history))
    loss_png(history, path.with_suffix(".loss.png"), "motion encoder (FID features)")
    return card


def encoder_path() -> Path:
    return get_settings().checkpoint_dir / ENCODER_NAME


def load_motion_encoder(path: Path | None = None) -> MotionAutoencoder:
    ck = load_checkpoint(path or encoder_path())
    model = MotionAutoencoder(EncoderConfig(**ck["config"]))
    model.load_state_dict(ck["state_dict"])
    return model.eval()
