"""The CMU take index (`cmu-index.csv`): true frame rates, descriptions and categories.

Trust this file's frame rate, not a BVH header (raw amc2bvh files say 30 fps and are 120).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

# Keyword tags over the descriptions (a take may have several); the first matching tag in
# this order is the take's primary category.
TAG_KEYWORDS: dict[str, tuple[str, ...]] = {
    "climb": ("climb", "hang", "pull up"),
    "reach": ("reach", "grab", "scoop", "lift arm"),
    "sit": ("sit",),
    "dance": ("dance",),
    "jump": ("jump", "jete"),
    "run": ("run", "jog"),
    "walk": ("walk", "stride", "navigate"),
    "sports": ("basketball", "swordplay", "punch"),
}


@dataclass(frozen=True)
class TakeInfo:
    subject: int
    trial: int
    description: str
    fps: float

    @property
    def name(self) -> str:
        return f"{self.subject:02d}_{self.trial:02d}"

    @property
    def tags(self) -> tuple[str, ...]:
        d = self.description.lower()
        return tuple(t for t, kws in TAG_KEYWORDS.items() if any(k in d for k in kws))

    @property
    def category(self) -> str:
        tags = self.tags
        return tags[0] if tags else "other"


def read_index(path: Path) -> dict[str, TakeInfo]:
    """Take name ("SS_TT") -> TakeInfo."""
    out: dict[str, TakeInfo] = {}
    with path.open(newline="") as fh:
        for row in csv.DictReader(fh):
            info = TakeInfo(
                int(row["Subject"]),
                int(row["Trial #"]),
                row["Motion Description"],
                float(row["framerate"]),
            )
            out[info.name] = info
    return out
