"""The feet on the floor, measured on the skinned mesh: the last correction of a motion.

Stage 2's projection works on joints; a foot's vertices reach lower than its joints once the
foot pitches (the toes of a heel raised off the floor), so a joint constraint alone lets the
mesh sink a few centimetres, or hover. `ground_feet` measures each foot's lowest vertex per
frame (canonical floor y = 0) and moves that foot's ankle and toe joints by damped
least-squares IK on the leg (`models/ik.py`):

- floor: a foot whose lowest vertex is below the floor comes up by that depth;
- support: where both feet are off the floor by more than `support_m`, the lower one comes
  down onto it (a reach, a sit and a walk always have a foot on the ground);
- foot lock: then, a joint of a foot on the floor (lowest vertex within `plant_m`) that moves
  slower than `plant_speed` is planted, and held at its horizontal position at the first
  frame of its planted segment (a segment that has slid `lock_drift` from its anchor starts
  again there, so the anchor stays within the leg's reach); where it lifts off, the held
  offset fades out over `release` frames. Stage 2's denoiser slides planted feet (its x_0
  feet skate 0.3 of the frames on captured key joints); this is the clean-up that motion
  capture pipelines run on foot contacts.

The vertical corrections are low-passed in time (`sigma` frames) so the foot does not jitter,
and the measure-and-solve loop runs `rounds` times so the peaks the filter softened are met.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from models.body import BodyModel
from models.body.mesh import SIDES, foot_vertex_ids
from models.body.model import apply_lbs, rest_positions_torch
from models.ik import solve_ik
from models.kinematics import ancestors, fk_subset
from models.rotations import matrix_to_6d, sixd_to_matrix
from models.skeleton import JOINT_INDEX
from models.temporal import gaussian_smooth, median_filter_bool


@dataclass(frozen=True)
class GroundingConfig:
    rounds: int = 8  # measure-and-solve rounds (at 4 a toe stayed 2.1 cm under the floor)
    # IK iterations per round: 2 (was 4) lands the feet as well or better in half the solves,
    # the round's re-measure does the rest (docs/performance.md: 70 real-scene and 80 clutter
    # reaches, interleaved: deepest foot vertex 0.13 vs 0.42 cm real, success 97.1 vs 97.1 % and
    # 81.2 vs 78.8 %, clutter FID 70.8 vs 71.6, Stage 2 0.92x)
    iters: int = 2
    damping: float = 0.01  # DLS damping (m^2)
    support_m: float = 0.01  # a lowest foot vertex higher than this is off the floor
    sigma: float = 1.5  # low-pass (frames) of the corrections
    tolerance_m: float = 0.002  # stop when no correction is larger
    foot_lock: bool = True
    plant_m: float = 0.05  # a foot whose lowest vertex is this close to the floor is on it
    # m/s, horizontal: a joint slower than this on the floor is planted (a swinging foot moves
    # at 3-5 m/s; Stage 2's sliding stance foot at the pelvis' speed, 1-2 m/s)
    plant_speed: float = 2.5
    lock_drift: float = 0.45  # m: a planted segment re-anchors after sliding this far
    release: int = 6  # frames over which a held offset fades after lift-off
    fps: float = 30.0


def foot_soles(
    body: BodyModel,
    feet: list[np.ndarray],
    rot: torch.Tensor,
    root: torch.Tensor,
    offsets: torch.Tensor,
) -> torch.Tensor:
    """(..., N, 2) lowest vertex height of each foot; rot (..., N, 22, 3, 3) local."""
    return Soles(body, feet, offsets)(rot, root)


class Soles:
    """Each foot's lowest vertex height, from the leg joints alone: a foot's vertices are
    weighted to its knee, ankle and toe only, so FK runs on the pelvis-to-toe chains (9 of
    the 22 joints) and LBS on those joints' columns of the feet's basis, made once per
    `ground_feet` call (its ~25 rounds pose the same vertices on the same body)."""

    def __init__(self, body: BodyModel, feet: list[np.ndarray], offsets: torch.Tensor) -> None:
        ids = np.concatenate(feet)
        self.n = len(feet[0])
        weighted = [int(j) for j in np.flatnonzero(np.asarray(body.dense_weights)[ids].any(0))]
        self.fk_joints = ancestors(weighted)
        self.at = [self.fk_joints.index(j) for j in weighted]
        self.offsets = offsets
        basis = body.lbs_basis(offsets, ids).unflatten(-1, (-1, 4))  # (..., V, 22, 4)
        self.basis = basis[..., weighted, :].flatten(-2)
        self.rest = rest_positions_torch(offsets)[..., weighted, :]

    def __call__(self, rot: torch.Tensor, root: torch.Tensor) -> torch.Tensor:
        return self.measure(rot, root)[0]

    def measure(
        self, rot: torch.Tensor, root: torch.Tensor
    ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """The heights (..., N, 2) and the FK they came from: `fk_subset` of `fk_joints`
        (positions, global rotations), which the grounding's IK reuses."""
        pos, grot = fk_subset(rot, root, self.offsets, self.fk_joints)
        r, p = grot[..., self.at, :, :], pos[..., self.at, :]
        mats = torch.cat([r, (p - (r @ self.rest[..., None])[..., 0])[..., None]], dim=-1)
        v = apply_lbs(mats, self.basis, axis=1)  # (..., N, V) heights
        low = torch.stack([v[..., : self.n].min(-1).values, v[..., self.n :].min(-1).values], -1)
        return low, (pos, grot)


def _joint_positions(
    rot: torch.Tensor, root: torch.Tensor, offsets: torch.Tensor, joints: list[int]
) -> torch.Tensor:
    """(..., N, len(joints), 3) FK positions of `joints` alone."""
    chain = ancestors(joints)
    pos, _ = fk_subset(rot, root, offsets, chain)
    return pos[..., [chain.index(j) for j in joints], :]


def corrections(soles: torch.Tensor, cfg: GroundingConfig) -> torch.Tensor:
    """(..., N, 2) foot soles -> (..., N, 2) vertical moves: sunk feet up, and the lower foot
    down where neither is on the floor."""
    up = (-soles).clamp_min(0.0)
    low, which = soles.min(-1)
    down = torch.where(low > cfg.support_m, low, torch.zeros_like(low))
    move = up.clone()
    for side in (0, 1):
        move[..., side] = move[..., side] - torch.where(which == side, down, 0.0)
    return move


def planted(
    soles: torch.Tensor, xz: torch.Tensor, side_of: torch.Tensor, cfg: GroundingConfig
) -> torch.Tensor:
    """soles (S, N, 2), xz (S, N, J, 2) foot-joint positions of side `side_of` (J,) -> (S, N, J)
    bool: on the floor and slow (majority-voted over 5 frames against flicker)."""
    step = torch.diff(xz, dim=1).norm(dim=-1)
    step = torch.cat([step[:, :1], step], dim=1)  # frame 0 moves as frame 1 does
    speed = gaussian_smooth(step, 1.0) * cfg.fps
    on = (soles[..., side_of] < cfg.plant_m) & (speed < cfg.plant_speed)
    return median_filter_bool(on)


def lock_offsets(xz: torch.Tensor, on: torch.Tensor, cfg: GroundingConfig) -> torch.Tensor:
    """xz (S, N, J, 2), on (S, N, J) -> (S, N, J, 2) horizontal moves that hold each planted
    segment at its anchor, faded out over `release` frames after it. A scan over the frames
    (an anchor depends on the one before), in NumPy: its ~10 operations a frame on (S, J)
    arrays cost ~1 us each there, ~10 us as torch calls (the same float32 arithmetic)."""
    x, down = xz.detach().cpu().numpy(), on.cpu().numpy()
    off = np.zeros_like(x)
    anchor = x[:, 0].copy()
    last = np.zeros_like(anchor)  # the offset at the last planted frame
    since = np.full(down.shape[::2], cfg.release + 1.0, dtype=x.dtype)  # since lift-off
    prev = np.zeros_like(down[:, 0])
    for t in range(x.shape[1]):
        here, now = x[:, t], down[:, t]
        far = np.sqrt(np.square(here - anchor).sum(-1)) > cfg.lock_drift
        anchor = np.where((now & (~prev | far))[..., None], here, anchor)
        held = anchor - here
        since = np.where(now, np.zeros_like(since), since + 1)
        fade = np.maximum(1.0 - since / (cfg.release + 1), 0.0).astype(x.dtype)
        last = np.where(now[..., None], held, last)
        off[:, t] = np.where(now[..., None], held, last * fade[..., None])
        prev = now
    return torch.from_numpy(off).to(xz.dtype)


def ground_feet(
    body: BodyModel,
    rot6d: torch.Tensor,
    root: torch.Tensor,
    offsets: torch.Tensor,
    cfg: GroundingConfig | None = None,
    keep_first: bool = True,
    pins: Sequence[tuple[str, int, tuple[float, float]]] = (),
) -> torch.Tensor:
    """rot6d (S, N, 22, 6), root (S, N, 3) canonical -> rot6d with the feet on the floor and
    planted feet held still (`keep_first`: frame 0, the start pose, is not changed). `pins`:
    foot goals (joint `left_foot` / `right_foot` / an ankle, frame, canonical xz) that the
    lock must not move: the planted segment holding a pin's frame is held at the pin (the
    foot's other joint moved by as much), not where the foot first touched down."""
    cfg = cfg or GroundingConfig()
    feet = foot_vertex_ids(body)
    joints = [JOINT_INDEX[f"{s}_{j}"] for j in ("ankle", "foot") for s in SIDES]
    side_of = torch.tensor([0, 1, 0, 1])
    rot = sixd_to_matrix(rot6d)
    with torch.no_grad():
        soles = Soles(body, feet, offsets)
        rot = _ground(soles, joints, side_of, rot, root, offsets, cfg, keep_first, None)
        if cfg.foot_lock:
            xz = _joint_positions(rot, root, offsets, joints)[..., [0, 2]]
            on = planted(soles(rot, root), xz, side_of, cfg)
            hold = _pin(xz + lock_offsets(xz, on, cfg), on, joints, pins, cfg.release)
            rot = _ground(soles, joints, side_of, rot, root, offsets, cfg, keep_first, hold)
            # where a held foot was out of the leg's reach, the floor and support again
            rot = _ground(soles, joints, side_of, rot, root, offsets, cfg, keep_first, None)
    out = matrix_to_6d(rot)
    if keep_first:  # exact: the solver's round-off must not move the start pose either
        out[:, 0] = rot6d[:, 0]
    return out


def _pin(
    hold: torch.Tensor,
    on: torch.Tensor,
    joints: list[int],
    pins: Sequence[tuple[str, int, tuple[float, float]]],
    release: int,
) -> torch.Tensor:
    """hold (S, N, 4, 2) with each pin's planted segment (or its frame alone, if the foot is
    not planted there) moved onto the pin, the same side's other foot joint with it, the move
    faded in and out over `release` frames around the segment (no jump where it starts)."""
    n = hold.shape[1]
    for name, f, xz in pins:
        j = joints.index(JOINT_INDEX[name])
        other = j + 2 if j < 2 else j - 2  # ankle <-> toe of the same side
        for s in range(hold.shape[0]):
            a = b = f
            if bool(on[s, f, j]):
                while a > 0 and bool(on[s, a - 1, j]):
                    a -= 1
                while b < n - 1 and bool(on[s, b + 1, j]):
                    b += 1
            shift = hold.new_tensor(xz) - hold[s, f, j]
            t = torch.arange(n, dtype=hold.dtype)
            gap = torch.clamp(torch.maximum(a - t, t - b), min=0.0)  # frames outside [a, b]
            w = (1.0 - gap / (release + 1)).clamp_min(0.0)[:, None]  # faded in and out
            hold[s, :, j] += w * shift
            hold[s, :, other] += w * shift
    return hold


def _ground(
    soles: Soles,
    joints: list[int],
    side_of: torch.Tensor,
    rot: torch.Tensor,
    root: torch.Tensor,
    offsets: torch.Tensor,
    cfg: GroundingConfig,
    keep_first: bool,
    hold: torch.Tensor | None,
) -> torch.Tensor:
    """The measure-and-solve rounds; `hold` (S, N, 4, 2): horizontal targets of the foot
    joints (None: as they are). A sample whose corrections are all within `tolerance_m` is
    done (after the first round with `hold`) and is not solved again: each sample's rounds
    are its own, whatever the others in the batch need. With `keep_first` frame 0 is not
    corrected, so its correction does not count either (a start pose hovering or sunk a
    little, as captured start frames are, kept every round running). Each round's FK is the
    measure's (`Soles`), reused by the IK's first iteration."""
    active = torch.ones(rot.shape[0], dtype=torch.bool)
    shared = soles.fk_joints == ancestors(joints)  # the measure's FK is the IK's first one
    at = [soles.fk_joints.index(j) for j in joints] if shared else []
    for k in range(cfg.rounds):
        sub_rot, sub_root = rot[active], root[active]
        heights, measured = soles.measure(sub_rot, sub_root)
        posed: tuple[torch.Tensor, torch.Tensor] | None = measured if shared else None
        move = corrections(heights, cfg)
        if keep_first:
            move[:, 0] = 0.0
        smooth = gaussian_smooth(move[..., None], cfg.sigma)[..., 0]
        # keep the full correction where a foot sinks: the filter must not leave it below
        smooth = torch.where(move > 0, torch.maximum(move, smooth), smooth)
        if keep_first:  # the start pose stays exact
            smooth[:, 0] = 0.0
        if posed is not None:
            pos = posed[0][..., at, :]
        else:
            pos = _joint_positions(sub_rot, sub_root, offsets, joints)
        target = pos.clone()
        target[..., 1] += smooth[:, :, side_of]
        if hold is not None:
            target[..., 0], target[..., 2] = hold[active, ..., 0], hold[active, ..., 1]
            if keep_first:
                target[:, 0] = pos[:, 0]
        if hold is None or k > 0:
            still = move.flatten(1).abs().max(1).values >= cfg.tolerance_m
            if not bool(still.any()):
                break
            sub_rot, sub_root, target = sub_rot[still], sub_root[still], target[still]
            if posed is not None:
                posed = (posed[0][still], posed[1][still])
            active = active.clone()
            active[active.clone()] = still
        rot = rot.clone()
        rot[active] = solve_ik(
            sub_rot,
            sub_root,
            offsets,
            joints,
            target,
            iters=cfg.iters,
            damping=cfg.damping,
            posed=posed,
        )
    return rot
