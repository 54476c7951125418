"""The data card (numbers a person checks) and a contact sheet of retargeted clips (PNG)."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from models.data.build import MotionData
from models.data.clips import FPS
from models.data.split import SPLITS
from models.data.windows import WINDOW_FRAMES, WINDOW_STRIDE, window_index
from models.skeleton import JOINT_NAMES, PARENTS, standing_height


def data_card(data: MotionData) -> dict:
    frames = int(data.lengths.sum())
    per_split = {}
    for split in SPLITS:
        idx = data.clip_indices(split)
        per_split[split] = {
            "clips": len(idx),
            "frames": int(data.lengths[idx].sum()) if idx else 0,
            "windows": len(window_index(data, split)),
            "subjects": sorted({data.clips[i]["subject"] for i in idx}),
            "categories": dict(Counter(data.clips[i]["category"] for i in idx)),
        }
    heights = standing_height(np.asarray(data.offsets))
    by_subject: dict[int, float] = {}
    for c, h in zip(data.clips, heights, strict=True):
        by_subject[c["subject"]] = round(float(h), 3)
    return {
        "clips": len(data.clips),
        "frames": frames,
        "fps": FPS,
        "minutes": round(frames / FPS / 60, 2),
        "window": {"frames": WINDOW_FRAMES, "stride": WINDOW_STRIDE},
        "sources": dict(Counter(c["source"] for c in data.clips)),
        "categories": dict(Counter(c["category"] for c in data.clips)),
        "tags": dict(Counter(t for c in data.clips for t in c["tags"])),
        "splits": per_split,
        "subject_height_m": by_subject,
        "build_seconds": round(data.build_seconds, 2),
        "cache_key": data.key,
    }


def contact_sheet(
    data: MotionData, path: Path, names: list[str] | None = None, poses_per_clip: int = 8
) -> Path:
    """Side-view stick figures over time, one row per clip, drawn from the stored positions."""
    all_names = [c["name"] for c in data.clips]
    names = names or [
        n for n in ("01_02", "02_01", "09_01", "13_10", "14_07", "16_01") if n in all_names
    ]
    fig, axes = plt.subplots(len(names), 1, figsize=(14, 2.6 * len(names)), squeeze=False)
    for ax, name in zip(axes[:, 0], names, strict=True):
        c = all_names.index(name)
        pos = np.asarray(data.clip_arrays(c)["positions"])
        picks = np.linspace(0, len(pos) - 1, poses_per_clip).astype(int)
        for k, f in enumerate(picks):
            p = pos[f] - pos[f, 0] * np.array([1, 0, 1])
            dx = k * 1.2
            for j, par in enumerate(PARENTS):
                if par >= 0:
                    side = JOINT_NAMES[j].split("_")[0]
                    col = {"left": "tab:red", "right": "tab:blue"}.get(side, "k")
                    ax.plot([p[par, 0] + dx, p[j, 0] + dx], [p[par, 1], p[j, 1]], c=col, lw=1.5)
            ax.text(dx, -0.15, f"t={f / FPS:.1f}s", fontsize=7, ha="center")
        ax.axhline(0, c="0.6", lw=0.8)
        ax.set_aspect("equal")
        ax.set_ylim(-0.25, 2.2)
        meta = data.clips[c]
        ax.set_title(
            f"{name} ({meta['source']}, {meta['description']}) — world x-y, red = left",
            fontsize=9,
            loc="left",
        )
        ax.set_xticks([])
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path
