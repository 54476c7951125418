"""Is a captured frame supported by the floor? The data has no scene: the actor of the
playground and "uneven terrain" takes stands on geometry that the clip does not record, and a
model trained on those frames over a flat floor learns to float.

`sole_clearance` estimates, per frame, how far the lower sole is above the clip's floor (y = 0
after `models.data.clips` levels the clip) from the toe and ankle joints, whose heights above
the sole in a planted foot are the medians over the contact frames of the built data.
`grounded_window` keeps a window when nearly every frame has a foot on the floor.
"""

from __future__ import annotations

import numpy as np

from models.skeleton import JOINT_INDEX

TOE_ABOVE_SOLE_M = 0.044  # toe-base joint above the sole, planted (median of contact frames)
ANKLE_ABOVE_SOLE_M = 0.080  # ankle joint above the sole, planted
SUPPORT_CLEARANCE_M = 0.05  # a sole higher than this is not on the floor
MAX_UNSUPPORTED_SHARE = 0.05  # a grounded window: at most this share of frames unsupported

_TOES = [JOINT_INDEX["left_foot"], JOINT_INDEX["right_foot"]]
_ANKLES = [JOINT_INDEX["left_ankle"], JOINT_INDEX["right_ankle"]]


def sole_clearance(positions: np.ndarray) -> np.ndarray:
    """(..., F, 22, 3) joint positions over a floor at y = 0 -> (..., F) lower sole height."""
    p = np.asarray(positions)
    toe = p[..., _TOES, 1].min(-1) - TOE_ABOVE_SOLE_M
    ankle = p[..., _ANKLES, 1].min(-1) - ANKLE_ABOVE_SOLE_M
    return np.minimum(toe, ankle)


def unsupported_share(positions: np.ndarray) -> np.ndarray:
    """(..., F, 22, 3) -> (...) share of frames whose lower sole is off the floor."""
    return (sole_clearance(positions) > SUPPORT_CLEARANCE_M).mean(-1)


def grounded_window(positions: np.ndarray) -> bool:
    return bool(unsupported_share(positions) <= MAX_UNSUPPORTED_SHARE)
