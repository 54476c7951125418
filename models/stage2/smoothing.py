"""Temporal low-pass of a sampled motion, key joints kept (on Stage 2's last step).

Stage 2's output jitters from frame to frame (joint acceleration 30-40 m/s^2 on the real-scene
reach set against 4-5 for captured motion): the free arm, the spine and the legs that the key
joints do not pin, and the per-frame corrections (projection IK). `smooth_motion`
low-passes every joint's local rotation in time (a Gaussian on the 6D features, `sigma`
frames, re-orthonormalized), keeps frame 0 (the start pose) exact, and puts the key joints
other than the pelvis (whose root channels are not filtered) back on Stage 1's trajectory by
damped least-squares IK (`models/ik.py`): the filter must not pull the hand off its goal.
`Stage2Sampler` runs it on the last x_0 after the key-joint projection and before the final
body-collision push, which has the last word on penetration (run after the push, the filter
undid part of it: real-scene success 0.84 -> 0.77).
"""

from __future__ import annotations

import torch

from models.ik import solve_ik
from models.rotations import matrix_to_6d, sixd_to_matrix
from models.skeleton import JOINT_INDEX
from models.temporal import gaussian_smooth

IK_ITERS = 8
IK_DAMPING = 1e-3  # m^2


def smooth_motion(
    rot6d: torch.Tensor,
    root: torch.Tensor,
    offsets: torch.Tensor,
    key_positions: torch.Tensor,
    joints: tuple[str, ...],
    sigma: float,
) -> torch.Tensor:
    """rot6d (S, N, 22, 6), root (S, N, 3), key_positions (S, N, K, 3) canonical positions of
    `joints` -> the low-passed rot6d (`sigma` <= 0: unchanged)."""
    if sigma <= 0:
        return rot6d
    rot = sixd_to_matrix(gaussian_smooth(rot6d, sigma))
    keep = [i for i, j in enumerate(joints) if j != "pelvis"]
    if keep:
        with torch.no_grad():
            rot = solve_ik(
                rot,
                root,
                offsets,
                [JOINT_INDEX[joints[i]] for i in keep],
                key_positions[:, :, keep],
                iters=IK_ITERS,
                damping=IK_DAMPING,
            )
    out = matrix_to_6d(rot)
    out[:, 0] = rot6d[:, 0]
    return out
