"""Paths and tunables shared by the motion package, from the environment (prefix GOALMOTION_).

Settings flow one way: read here once, passed into constructors; nothing below reads the
environment itself.
"""

from functools import lru_cache
from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

PROJECT_ROOT = Path(__file__).resolve().parent.parent


class ModelSettings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="GOALMOTION_")

    data_dir: Path = Field(
        default=PROJECT_ROOT.parent / "shared" / "data",
        description="Third-party data (CMU mocap, body mesh, scenes); read only.",
    )
    cache_dir: Path = Field(
        default=PROJECT_ROOT / ".cache",
        description="Derived, git-ignored caches (dataset build, scene cache).",
    )
    checkpoint_dir: Path = Field(
        default=PROJECT_ROOT / "models" / "checkpoints",
        description="Trained checkpoints the pipeline loads (committed in the repository).",
    )
    artifacts_dir: Path = Field(
        default=PROJECT_ROOT / "artifacts",
        description="Human-facing outputs (data card PNG, scene slices), git-ignored.",
    )

    @property
    def mocap_dir(self) -> Path:
        return self.data_dir / "cmu-mocap"

    @property
    def body_dir(self) -> Path:
        return self.data_dir / "body"

    @property
    def scenes_dir(self) -> Path:
        return self.data_dir / "scenes"


@lru_cache
def get_settings() -> ModelSettings:
    return ModelSettings()
