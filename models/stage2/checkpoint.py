"""Load a trained Stage 2 checkpoint (EMA weights)."""

from __future__ import annotations

from pathlib import Path

from models.settings import get_settings
from models.stage2.model import MotionDenoiser, Stage2Config
from models.training import load_checkpoint, with_weights


def stage2_path(folder: Path | None = None) -> Path:
    return (folder or get_settings().checkpoint_dir) / "stage2.pt"


def load_stage2(path: Path) -> MotionDenoiser:
    ck = load_checkpoint(path)
    if ck.get("kind") != "stage2":
        raise ValueError(f"{path} is not a Stage 2 checkpoint")
    config = Stage2Config.from_dict(ck["config"])
    model = with_weights(lambda: MotionDenoiser(config), ck["state_dict"])
    return model.eval()
