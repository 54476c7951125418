"""Damped least-squares IK on the skeleton, batched over frames (and samples).

Targets are joint positions; the variables are small world-frame rotations w_j of the joints
on the chains from the root to each target joint (root rotation and translation excluded).
Per iteration, for every frame independently (Buss, "Introduction to inverse kinematics with
Jacobian transpose, pseudoinverse and damped least squares methods", 2004, eq. 11, with a
per-joint cost):

  J_{t,j} = [p_j - p_t]_x            (d p_t / d w_j: rotating joint j about its own position)
  dw      = C^-1 J^T (J C^-1 J^T + lambda I)^-1 e,   e = target - p_t  (rows of inactive
                                                                        targets zeroed)
  R_j    <- G_parent(j)^T exp(dw_j) G_parent(j) R_j   (the world rotation in the parent frame)

C holds a cost per joint (a stiff spine, free limbs), so the arm does most of the work of a
wrist target. A few iterations converge to sub-centimetre error for reachable targets; an
unreachable target gets the least-squares compromise.
"""

from __future__ import annotations

import torch

from models.kinematics import ancestors, fk_subset
from models.rotations import axis_angle_to_matrix, skew
from models.skeleton import JOINT_NAMES, PARENTS

SPINE = ("spine1", "spine2", "spine3", "neck")
SPINE_COST = 6.0  # the spine resists 6x more than a limb joint


def chain(joint: int) -> list[int]:
    """The joints whose rotation moves `joint` (its ancestors), root excluded."""
    out = []
    j = PARENTS[joint]
    while j > 0:
        out.append(j)
        j = PARENTS[j]
    return out[::-1]


def solve_ik(
    rot: torch.Tensor,
    root: torch.Tensor,
    offsets: torch.Tensor,
    target_joints: list[int],
    targets: torch.Tensor,
    active: torch.Tensor | None = None,
    iters: int = 4,
    damping: float = 1e-3,
    max_error_m: float | None = None,
    posed: tuple[torch.Tensor, torch.Tensor] | None = None,
) -> torch.Tensor:
    """rot (..., 22, 3, 3) local rotations, root (..., 3), targets (..., T, 3) for
    `target_joints`, active (..., T) in [0, 1] (None: all) -> new local rotations.
    `max_error_m`: each iteration moves toward a target at most this far (the error vector
    clamped, Buss & Kim 2005: a far or unreachable target then pulls steadily instead of
    swinging the chain). `posed`: `fk_subset(rot, root, offsets, ancestors(target_joints))`
    where the caller has it already (the first iteration's FK is then not redone)."""
    if not target_joints:
        return rot
    var = sorted({j for t in target_joints for j in chain(t)})
    joints = ancestors(target_joints)  # what FK must compute
    at = {j: i for i, j in enumerate(joints)}
    # gathers by index_select (a plain indexed copy: at these sizes advanced indexing costs
    # more than the arithmetic)
    t_at = torch.tensor([at[t] for t in target_joints])
    v_at = torch.tensor([at[j] for j in var])
    parents = torch.tensor([at[PARENTS[j]] for j in var])
    var_at = torch.tensor(var)
    cost = torch.tensor(
        [SPINE_COST if JOINT_NAMES[j] in SPINE else 1.0 for j in var], dtype=rot.dtype
    ).repeat_interleave(3)
    # which variable moves which target
    moves = torch.tensor(
        [[float(j in chain(t)) for j in var] for t in target_joints], dtype=rot.dtype
    )[:, :, None, None]
    n_t, n_v = len(target_joints), len(var)
    eye = torch.eye(3 * n_t, dtype=rot.dtype)
    for it in range(iters):
        if it == 0 and posed is not None:
            pos, grot = posed
        else:
            pos, grot = fk_subset(rot, root, offsets, joints)
        p_t = pos.index_select(-2, t_at)  # (..., T, 3)
        e = targets - p_t
        if active is not None:
            e = e * active[..., None]
        if max_error_m is not None:
            n = e.norm(dim=-1, keepdim=True)
            e = e * (n.clamp(max=max_error_m) / n.clamp_min(1e-9))
        # J: (..., 3T, 3V)
        diff = pos.index_select(-2, v_at)[..., None, :, :] - p_t[..., :, None, :]  # (..., T, V, 3)
        blocks = skew(diff) * (moves if active is None else moves * active[..., None, None, None])
        jac = blocks.transpose(-3, -2).reshape(*blocks.shape[:-4], 3 * n_t, 3 * n_v)
        jc = jac / cost
        a = jc @ jac.transpose(-1, -2) + damping * eye
        y = torch.linalg.solve(a, e.reshape(*e.shape[:-2], 3 * n_t, 1))
        dw = (jc.transpose(-1, -2) @ y)[..., 0].unflatten(-1, (n_v, 3))  # (..., V, 3)
        gp = grot.index_select(-3, parents)  # every update uses this iteration's FK
        delta = gp.transpose(-1, -2) @ axis_angle_to_matrix(dw) @ gp
        rot = rot.index_copy(-3, var_at, delta @ rot.index_select(-3, var_at))
    return rot
