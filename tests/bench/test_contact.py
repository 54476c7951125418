"""The contact bench's goals, read off a captured window."""

import numpy as np

from bench.contact import MARGIN, contact_goals
from models.skeleton import JOINT_INDEX


def _walk(n: int = 120) -> np.ndarray:
    """A stick figure: the left toe planted on frames 30-70, the right one planted on 50-100,
    otherwise lifted; the right wrist still on 60-64, the left one always moving."""
    pos = np.zeros((n, 22, 3))
    pos[:, :, 1] = 0.5
    t = np.arange(n) / 30.0
    for name in ("left_foot", "right_foot", "left_ankle", "right_ankle"):
        pos[:, JOINT_INDEX[name], 1] = 0.3  # lifted
        pos[:, JOINT_INDEX[name], 2] = t  # and moving
    for name, (a, b) in (("left_foot", (30, 71)), ("right_foot", (50, 101))):
        j = JOINT_INDEX[name]
        pos[a:b, j, 1] = 0.02
        pos[a:b, j, 2] = pos[a, j, 2]
    lw, rw = JOINT_INDEX["left_wrist"], JOINT_INDEX["right_wrist"]
    pos[:, lw, 0] = 2.0 * t
    pos[:, rw, 0] = 2.0 * t
    pos[60:65, rw, 0] = pos[60, rw, 0]
    pos[65:, rw, 0] = pos[60, rw, 0] + 2.0 * (t[65:] - t[64])
    return pos


def test_contact_goals_are_planted_toes_and_a_held_hand_at_intermediate_frames():
    pos = _walk()
    goals = {j: (f, p) for j, f, p in contact_goals(pos, episode=1)}  # odd: the right hand
    assert set(goals) == {"left_foot", "right_foot", "right_wrist"}
    f, p = goals["left_foot"]
    assert 30 < f < 70 and np.allclose(p, pos[f, JOINT_INDEX["left_foot"]])
    f, _ = goals["right_foot"]
    assert 50 < f <= len(pos) - 1 - MARGIN
    assert 60 <= goals["right_wrist"][0] <= 64
    # the left hand never holds still: no hand goal on an even episode
    assert "left_wrist" not in {j for j, _, _ in contact_goals(pos, episode=0)}
