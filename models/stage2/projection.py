"""Key-joint projection inside Stage 2 sampling (spatial guidance on x_0, no gradient through
the network, in the spirit of OmniControl's inner-loop guidance): before each scheduler step
the x_0 estimate's local rotations are moved by damped least-squares IK (`models/ik.py`) so
that FK puts every key joint on its target, and the feet the model itself marks as planted
stay where they were put down. The denoiser's remaining steps then smooth what the projection
changed (the pelvis key joint goes into the root channels by imputation, not by IK).

Feet: every foot joint (ankles, toes) not itself a key joint gets a target on every frame,
solved on its leg chain: its own position, except that (foot lock) within a segment of frames
whose predicted contact is > 0.5 (majority-voted over 5 frames), whose sole is on the floor
(`lock_height`), that moves slower than `lock_speed` and has not drifted from its anchor by
more than `lock_drift` (the model's contact channel may call a whole walk planted) an ankle
is held at its horizontal position at the segment's first frame, (floor) no joint goes below
its clearance above the canonical floor y = 0 (`clearance`: the joint's height above the mesh's
sole in a planted foot, so that no foot vertex sinks), and (support) in every frame the lower
foot stands on the floor: where both feet are above it, the lower one's targets come down by
its height (a reach never jumps; Stage 1 keeps the pelvis low enough for the leg to reach). The
target trajectory is low-passed in time (`target_sigma`) so that it never jumps where a segment
starts or ends, and the floor and support are applied again after it. A model without contact
channels has no foot lock.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from models.ik import solve_ik
from models.kinematics import ancestors, fk_subset
from models.rotations import matrix_to_6d, sixd_to_matrix
from models.skeleton import FEET, FLOOR_CLEARANCE_M, JOINT_INDEX
from models.temporal import gaussian_smooth, median_filter_bool


@dataclass(frozen=True)
class ProjectionConfig:
    iters: int = 3  # IK iterations per denoising step (0: off)
    final_iters: int = 8  # on the last one (its x_0 is the output: the key joints end exact)
    foot_lock: bool = True  # hold predicted-planted ankles in place
    floor: bool = True  # no foot joint below the floor (y = 0 canonical)
    support: bool = True  # the lower foot on the floor in every frame
    clearance: tuple[float, float, float, float] = FLOOR_CLEARANCE_M  # FEET order
    contact_threshold: float = 0.5
    lock_height: float = 0.05  # a foot locks only with its sole this close to the floor (m)
    lock_speed: float = 1.0  # and only while slower than this (m/s, horizontal)
    lock_drift: float = 0.30  # and within this of its anchor (m, horizontal)
    fps: float = 30.0
    from_step: float = 0.5  # fraction of the denoising steps run before projecting
    target_sigma: float = 2.0  # low-pass (frames) of the foot targets
    damping: float = 1e-3  # DLS damping (m^2) of the key-joint targets
    foot_damping: float = 0.1  # and of the foot targets (a straight leg is singular)
    max_error_m: float | None = None  # per-iteration step toward a key-joint target (None: any)


def foot_anchors(ankle: torch.Tensor, contact: torch.Tensor) -> torch.Tensor:
    """ankle (S, N, A, 3) foot-joint positions, contact (S, N, A) bool -> (S, N, A, 3) targets: the
    position at the first frame of each contact segment (horizontal), the height as is."""
    n = ankle.shape[1]
    prev = torch.cat([torch.zeros_like(contact[:, :1]), contact[:, :-1]], dim=1)
    start = contact & ~prev
    frames = torch.arange(n).view(1, n, 1).expand_as(contact)
    idx = torch.where(start, frames, torch.zeros_like(frames)).cummax(dim=1).values
    anchor = ankle.gather(1, idx[..., None].expand_as(ankle))
    return torch.cat([anchor[..., :1], ankle[..., 1:2], anchor[..., 2:]], dim=-1)


def foot_targets(
    cur: torch.Tensor, feet: list[int], contacts: torch.Tensor | None, cfg: ProjectionConfig
) -> torch.Tensor:
    """cur (S, N, F, 3) foot-joint positions -> targets: planted ankles held at their
    segment's anchor (contacts majority-voted over 5 frames against flicker), every joint
    above its floor clearance, then low-passed in time so that no target jumps where a
    segment starts or ends."""
    tgt = cur.clone()
    if cfg.foot_lock and contacts is not None:
        ch = [FEET.index(f) for f in feet]
        ankle = torch.tensor([f in FEET[:2] for f in feet])  # the toes follow the ankle
        on = median_filter_bool(contacts[..., ch] > cfg.contact_threshold) & ankle
        low = torch.tensor([cfg.clearance[FEET.index(f)] for f in feet])
        on = on & (cur[..., 1] - low < cfg.lock_height)  # a planted foot is on the floor
        step = torch.diff(cur[..., [0, 2]], dim=1, prepend=cur[:, :1, :, [0, 2]])
        speed = gaussian_smooth(step.norm(dim=-1), 1.0) * cfg.fps
        on = on & (speed < cfg.lock_speed)  # a swinging foot is not planted, whatever it says
        for _ in range(2):  # nor one far from its anchor (the anchor would be out of reach)
            drift = (cur - foot_anchors(cur, on))[..., [0, 2]].norm(dim=-1)
            on = on & (drift < cfg.lock_drift)
        tgt = torch.where(on[..., None], foot_anchors(cur, on), tgt)
        for t, toe in enumerate(feet):  # a toe moves with its ankle
            k = FEET.index(toe)
            if k >= 2 and FEET[k - 2] in feet:
                a = feet.index(FEET[k - 2])
                tgt[:, :, t] = cur[:, :, t] + tgt[:, :, a] - cur[:, :, a]
    low = torch.tensor([cfg.clearance[FEET.index(f)] for f in feet])
    tgt = _on_floor(tgt, feet, low, cfg)
    tgt = gaussian_smooth(tgt, cfg.target_sigma)
    return _on_floor(tgt, feet, low, cfg)


def _on_floor(
    tgt: torch.Tensor, feet: list[int], low: torch.Tensor, cfg: ProjectionConfig
) -> torch.Tensor:
    """Floor: every foot joint at least its clearance up. Support: per frame, the foot whose
    sole is lower comes down onto the floor (both of its joints by the same amount)."""
    tgt = tgt.clone()
    if cfg.floor:
        tgt[..., 1] = torch.maximum(tgt[..., 1], low)
    if not cfg.support:
        return tgt
    sole = tgt[..., 1] - low  # (S, N, F) each joint's sole height
    sides = [[i for i, f in enumerate(feet) if FEET.index(f) % 2 == side] for side in (0, 1)]
    if not all(sides):
        return tgt
    per_side = torch.stack([sole[..., ids].min(-1).values for ids in sides], -1)  # (S, N, 2)
    lift, lower = per_side.min(-1)  # (S, N)
    drop = lift.clamp_min(0.0)
    for side, ids in enumerate(sides):
        on = (lower == side).to(tgt.dtype) * drop
        tgt[..., ids, 1] = tgt[..., ids, 1] - on[..., None]
    return tgt


def project(
    rot6d: torch.Tensor,
    root: torch.Tensor,
    offsets: torch.Tensor,
    targets: torch.Tensor,
    target_names: tuple[str, ...],
    contacts: torch.Tensor | None,
    cfg: ProjectionConfig,
    final: bool = False,
) -> torch.Tensor:
    """rot6d (S, N, 22, 6), root (S, N, 3), targets (S, N, K, 3) canonical positions of
    `target_names`, contacts (S, N, 4) or None -> projected rot6d (`final`: the last
    denoising step, `final_iters` IK iterations)."""
    if cfg.iters <= 0:
        return rot6d
    iters = cfg.final_iters if final else cfg.iters
    keep = [i for i, n in enumerate(target_names) if n != "pelvis"]
    joints = [JOINT_INDEX[target_names[i]] for i in keep]
    rot = sixd_to_matrix(rot6d)
    feet = [f for f in FEET if f not in joints]
    if feet and (cfg.foot_lock or cfg.floor):  # the legs first, strongly damped
        legs = ancestors(feet)
        posed = fk_subset(rot, root, offsets, legs)  # the IK's first FK too
        rot = solve_ik(
            rot,
            root,
            offsets,
            feet,
            foot_targets(posed[0][:, :, [legs.index(f) for f in feet]], feet, contacts, cfg),
            iters=iters,
            damping=cfg.foot_damping,
            posed=posed,
        )
    if joints:
        rot = solve_ik(
            rot,
            root,
            offsets,
            joints,
            targets[:, :, keep],
            iters=iters,
            damping=cfg.damping,
            max_error_m=cfg.max_error_m,
        )
    return matrix_to_6d(rot)
