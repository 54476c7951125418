"""The committed train / val / test split (`split.json` beside this file)."""

from __future__ import annotations

import json
from pathlib import Path

SPLIT_FILE = Path(__file__).with_name("split.json")
SPLITS = ("train", "val", "test")


def load_split(path: Path = SPLIT_FILE) -> dict:
    return json.loads(path.read_text())


def split_of(take: str, split: dict) -> str:
    """Which split a take ("SS_TT") belongs to."""
    subject = int(take.split("_")[0])
    for name in ("test", "val"):
        part = split[name]
        if take in part["takes"] or subject in part["subjects"]:
            return name
    return "train"
