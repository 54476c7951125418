"""Load a trained Stage 1 checkpoint: the denoiser (EMA weights) and its box MLP."""

from __future__ import annotations

from pathlib import Path

from models.settings import get_settings
from models.stage1.boxmlp import BoxMLP
from models.stage1.model import KeyJointDenoiser, Stage1Config
from models.tasks import stage1_checkpoint
from models.training import load_checkpoint, with_weights


def stage1_path(task: str, folder: Path | None = None) -> Path:
    return stage1_checkpoint(task, folder or get_settings().checkpoint_dir)


def load_stage1(path: Path) -> tuple[KeyJointDenoiser, BoxMLP]:
    ck = load_checkpoint(path)
    if ck.get("kind") != "stage1":
        raise ValueError(f"{path} is not a Stage 1 checkpoint")
    config = Stage1Config.from_dict(ck["config"])
    model = with_weights(lambda: KeyJointDenoiser(config), ck["state_dict"])
    extra = ck["extra"]
    box = with_weights(lambda: BoxMLP(**extra["box_mlp_config"]), extra["box_mlp"])
    return model.eval(), box.eval()
