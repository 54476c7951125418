"""Is a captured frame on the floor: hand-made joint heights, and the grounded-window filter
on the built data (the playground climbs and the uneven-terrain walks stay out)."""

import numpy as np

from models.data.support import (
    ANKLE_ABOVE_SOLE_M,
    SUPPORT_CLEARANCE_M,
    TOE_ABOVE_SOLE_M,
    grounded_window,
    sole_clearance,
)
from models.data.windows import window_index
from models.skeleton import JOINT_INDEX


def _feet(ankle_y: float, toe_y: float, frames: int = 10) -> np.ndarray:
    p = np.zeros((frames, 22, 3))
    p[:, :, 1] = 1.0  # everything else far up
    for side in ("left", "right"):
        p[:, JOINT_INDEX[f"{side}_ankle"], 1] = ankle_y
        p[:, JOINT_INDEX[f"{side}_foot"], 1] = toe_y
    return p


def test_sole_clearance_reads_the_lower_of_heel_and_toe():
    planted = _feet(ANKLE_ABOVE_SOLE_M, TOE_ABOVE_SOLE_M)
    assert np.allclose(sole_clearance(planted), 0.0)
    tiptoe = _feet(ANKLE_ABOVE_SOLE_M + 0.08, TOE_ABOVE_SOLE_M)  # heel up, toes down
    assert np.allclose(sole_clearance(tiptoe), 0.0)
    floating = _feet(ANKLE_ABOVE_SOLE_M + 0.3, TOE_ABOVE_SOLE_M + 0.3)
    assert np.allclose(sole_clearance(floating), 0.3)


def test_a_window_with_a_few_floating_frames_is_still_grounded():
    p = _feet(ANKLE_ABOVE_SOLE_M, TOE_ABOVE_SOLE_M, frames=100)
    p[:4, :, 1] += SUPPORT_CLEARANCE_M + 0.1  # 4 % of the frames off the floor
    assert grounded_window(p)
    p[:10, :, 1] += SUPPORT_CLEARANCE_M + 0.1  # 10 %
    assert not grounded_window(p)


def test_grounded_training_windows_leave_out_the_climbs_and_uneven_terrain(dataset):
    names = {c["name"]: i for i, c in enumerate(dataset.clips)}
    every = window_index(dataset, "train", stride=15)
    kept = window_index(dataset, "train", stride=15, grounded=True)
    assert 0 < len(kept) < len(every)
    clips = {int(c) for c, _ in kept}
    for take in ("03_03", "03_04"):  # walk on uneven terrain: the actor is on geometry
        assert names[take] not in clips
    assert names["06_13"] in clips  # basketball on a flat floor
    climb = sum(dataset.clips[int(c)]["category"] == "climb" for c, _ in kept)
    assert climb < 0.25 * sum(dataset.clips[int(c)]["category"] == "climb" for c, _ in every)
