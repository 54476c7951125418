"""Climbing in the motion set: which takes climb, when a limb holds on, and the windows.

The climbing takes are subject 01's playground takes (a jungle gym, `cmu-index.csv`: "climb",
"hang", "pull up"); the data has no geometry for them. A limb *holds* at a frame when its joint
moves slower than `HOLD_SPEED_MPS` (a hand on a bar, a foot on a rung or on the floor). A climb
window (paper Task 2) is a window whose four limbs all hold at its first and its last frame
while at least one of those eight holds is off the floor, and some limb moves between them.
"""

from __future__ import annotations

import numpy as np

from models.data.build import MotionData
from models.data.clips import FPS
from models.data.windows import WINDOW_FRAMES
from models.skeleton import LIMB_IDS

HOLD_SPEED_MPS = 0.35
OFF_FLOOR_M = 0.25  # a foot joint this high (or a hand this high above 1.9 m) is on a hold
HAND_HIGH_M = 1.9
MIN_MOVE_M = 0.25  # the largest limb displacement between the two ends of a climb window


def climb_clips(data: MotionData, split: str) -> list[int]:
    """The clip indices of a split's climbing takes."""
    return [c for c in data.clip_indices(split) if data.clips[c]["category"] == "climb"]


def limb_holds(
    positions: np.ndarray, fps: float = FPS, speed_mps: float = HOLD_SPEED_MPS
) -> np.ndarray:
    """(F, 22, 3) -> (F, 4) bool: each limb of LIMBS slower than `speed_mps`."""
    p = positions[:, list(LIMB_IDS)]
    speed = np.linalg.norm(np.gradient(p, axis=0), axis=-1) * fps
    return speed < speed_mps


def off_floor(points: np.ndarray) -> np.ndarray:
    """(..., 4, 3) limb positions (LIMBS order) -> (..., 4) bool: on a hold above the floor."""
    y = points[..., 1]
    high = np.array([HAND_HIGH_M, HAND_HIGH_M, OFF_FLOOR_M, OFF_FLOOR_M])
    return y > high


def is_climb_window(positions: np.ndarray, hold_speed_mps: float = HOLD_SPEED_MPS) -> bool:
    """Whether a captured window (N, 22, 3), floor y = 0, is a climb episode (module doc)."""
    holds = limb_holds(positions, speed_mps=hold_speed_mps)
    if not (holds[0].all() and holds[-1].all()):
        return False
    ends = positions[[0, -1]][:, list(LIMB_IDS)]  # (2, 4, 3)
    if not off_floor(ends).any():
        return False
    return float(np.linalg.norm(ends[1] - ends[0], axis=-1).max()) >= MIN_MOVE_M


def climb_window_index(
    data: MotionData, split: str, stride: int, episodes_only: bool = False
) -> np.ndarray:
    """(W, 2) (clip, start frame) windows of a split's climbing takes; `episodes_only` keeps
    the climb episodes (`is_climb_window`)."""
    rows = []
    for c in climb_clips(data, split):
        n, s0 = int(data.lengths[c]), int(data.starts[c])
        for s in range(0, n - WINDOW_FRAMES + 1, stride):
            if episodes_only and not is_climb_window(
                np.asarray(data.positions[s0 + s : s0 + s + WINDOW_FRAMES])
            ):
                continue
            rows.append((c, s))
    return np.array(rows, dtype=np.int64).reshape(-1, 2)
