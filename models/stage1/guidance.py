"""Sampling-time guidance for Stage 1 (paper eqs. 1-3), as per-sample losses on the x_0
estimate's key-joint features (B, N, K, 9) in the canonical frame.

  L_start = sum_k || x_0[0, k] - s_k ||^2                        (eq. 1: the start state)
  L_goal  = sum_g || p_{j_g}(f_g) - g ||^2                        (eq. 2: any joint, any frame)
  L_coll  = mean_f sum_{b, p} relu(m - SDF(T(box_{f,b}(p))))^2    (eq. 3, smoothed)
  L_grnd  = sum_f relu(y_pelvis(f) - y_max)^2 + relu(y_min - y_pelvis(f))^2  (ours)
  L_rch   = sum_f relu(||xz_wrist(f) - xz_pelvis(f)|| - r)^2                 (ours)
  L_sup   = sum_f relu(min_k y_foot_k(f) - y_foot_max)^2                    (ours, no pelvis)

The paper's collision term counts points inside obstacles with an indicator, which has no
gradient; here each point sampled in the two body boxes (predicted by the box MLP from the key
joints) pays the squared penetration depth beyond a margin m, which is C^1 and zero when the
boxes are clear. SDF is the scene's (world), T maps canonical points to the world. The
grounding term keeps the pelvis key joint at most `ground_rise_m` above its standing height at
the start (y_max): the body stands on the floor of the canonical frame and reaches a high goal
with its arm, not by rising into the air; and at least y_min (`ground_drop_m` below standing):
a crouch, not a kneel on the way to the goal. The reach term keeps each guided wrist within r
horizontally of the pelvis (`reach_horizontal_m`, scaled by body height; captured motion: 99 %
of frames within 0.65 m for a 1.70 m body): without it the goal term pulls the wrist alone
and a pelvis left 0.9 m away leaves Stage 2 a key joint no arm can reach (10-14 cm misses).
A task whose key joints are the hands and feet (contact) has no pelvis to hold down; its
support term keeps the lower foot key joint within `ground_rise_m` of its standing height in
every frame (it is part of "ground"): Stage 2 puts the root where the limbs say, and limbs
that drift up lift the whole body off the floor.
Every weight and schedule is in `GuidanceConfig`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from models.body.boxes import BodyBoxes, box_points, unit_box_grid
from models.environment import Environment, Frame
from models.request import GuidanceConfig
from models.rotations import sixd_to_matrix
from models.stage1.boxmlp import BoxMLP

# points per box axis where box penetration is measured (report, ranking, benchmarks)
REPORT_BOX_GRID = 3
GRIP_DEPTH_M = 0.02  # climb: a limb joint deeper than this inside the scene is pushed out


@dataclass
class Goal:
    joint: int  # index into the task's key joints
    frame: int
    position: np.ndarray  # (3,) canonical


@dataclass
class Objective:
    """The guidance losses of one request."""

    config: GuidanceConfig
    env: Environment | None
    frame: Frame
    box_mlp: BoxMLP | None
    shape: torch.Tensor  # (10,)
    start: torch.Tensor | None  # (K, 9) canonical
    goals: list[Goal]
    pelvis: int | None = None  # index of the pelvis among the key joints, if it is one
    pelvis_max_y: float | None = None  # canonical; None: no grounding term
    pelvis_min_y: float = -1e9  # canonical
    reach_joints: tuple[int, ...] = ()  # key joints (wrists) held within reach of the pelvis
    reach_m: float = 0.0  # horizontal reach r (m) of this body
    feet: tuple[int, ...] = ()  # key joints (toes) of which the lower one stays down
    feet_max_y: float | None = None  # canonical; None: no support term
    facing: tuple[int, int, np.ndarray] | None = None  # sit: (joint, frame, unit xz canonical)
    hold_hands: tuple[int, ...] = ()  # climb: key joints of which one stays on the scene
    hold_feet: tuple[int, ...] = ()  # climb: key joints of which one stays on the scene
    unit: torch.Tensor = field(init=False)

    def __post_init__(self) -> None:
        self.unit = torch.as_tensor(unit_box_grid(self.config.box_grid), dtype=torch.float32)
        self.report_unit = torch.as_tensor(unit_box_grid(REPORT_BOX_GRID), dtype=torch.float32)

    def boxes(self, feats: torch.Tensor) -> BodyBoxes:
        return self.box_mlp(feats, self.shape)

    def box_sdf(
        self, feats: torch.Tensor, stride: int = 1, unit: torch.Tensor | None = None
    ) -> torch.Tensor:
        """(B, N / stride, 2, P) scene SDF at points sampled in the predicted boxes (the
        guidance grid unless `unit` is given)."""
        grid = self.unit if unit is None else unit
        pts = box_points(self.boxes(feats[:, ::stride]), grid)  # (B, N', 2, P, 3)
        return self.env.sdf(self.frame.to_world_torch(pts))

    def losses(self, feats: torch.Tensor) -> dict[str, torch.Tensor]:
        """Per-sample losses (B,) for features (B, N, K, 9)."""
        b = feats.shape[0]
        zero = feats.new_zeros(b)
        out = {
            "start": zero,
            "goal": zero,
            "collision": zero,
            "ground": zero,
            "reach": zero,
            "hold": zero,
            "facing": zero,
        }
        if self.start is not None:
            out["start"] = (feats[:, 0] - self.start).square().sum((-1, -2))
        if self.goals:
            err = [
                (feats[:, g.frame, g.joint, :3] - feats.new_tensor(g.position)).square().sum(-1)
                for g in self.goals
            ]
            out["goal"] = torch.stack(err, -1).sum(-1)
        if self.config.collision and self.env is not None and self.box_mlp is not None:
            d = self.box_sdf(feats, self.config.collision_frame_stride)
            pen = (self.config.margin_m - d).clamp_min(0).square()
            out["collision"] = pen.sum((2, 3)).mean(1)  # summed over box points, per frame
        if self.grounded:
            y = feats[:, :, self.pelvis, 1]
            rise, drop = y - self.pelvis_max_y, self.pelvis_min_y - y
            out["ground"] = (rise.clamp_min(0).square() + drop.clamp_min(0).square()).sum(-1)
        elif self.feet and self.feet_max_y is not None:
            low = feats[:, :, list(self.feet), 1].min(-1).values
            out["ground"] = (low - self.feet_max_y).clamp_min(0).square().sum(-1)
        if self.pelvis is not None and self.reach_joints and self.reach_m > 0:
            xz = feats[..., [0, 2]]
            hub = xz[:, :, self.pelvis : self.pelvis + 1]
            gap = (xz[:, :, list(self.reach_joints)] - hub).norm(dim=-1)
            out["reach"] = (gap - self.reach_m).clamp_min(0).square().sum((1, 2))
        if self.facing is not None:
            # sit: the pelvis faces away from the seat's back at the end (its +Z axis)
            j, f, want = self.facing
            fwd = sixd_to_matrix(feats[:, f, j, 3:9])[..., [0, 2], 2]  # (B, 2)
            fwd = torch.nn.functional.normalize(fwd, dim=-1)
            out["facing"] = 1.0 - (fwd * fwd.new_tensor(want)).sum(-1)
        if self.hold_hands and self.hold_feet and self.env is not None:
            # a climber hangs on: in every frame a hand and a foot within hold_m of the scene
            # (holds, wall, floor)
            # and none of them inside it (a grip is on the surface, not through it)
            limbs = list(self.hold_hands + self.hold_feet)
            d = self.env.sdf(self.frame.to_world_torch(feats[:, :, limbs, :3]))  # (B, N, L)
            nh = len(self.hold_hands)
            hold = (-d - GRIP_DEPTH_M).clamp_min(0).square().sum((1, 2))
            for part in (d[..., :nh], d[..., nh:]):
                near = part.min(-1).values  # (B, N)
                hold = hold + (near - self.config.hold_m).clamp_min(0).square().sum(-1)
            out["hold"] = hold
        return out

    @property
    def grounded(self) -> bool:
        return self.pelvis is not None and self.pelvis_max_y is not None

    def clamp_ground(self, feats: torch.Tensor) -> torch.Tensor:
        """The pelvis key joint held in [y_min, y_max] (after sampling, a hard bound)."""
        if not self.grounded:
            return feats
        out = feats.clone()
        y = out[:, :, self.pelvis, 1]
        out[:, :, self.pelvis, 1] = y.clamp(min=self.pelvis_min_y, max=self.pelvis_max_y)
        return out

    def total(self, feats: torch.Tensor) -> torch.Tensor:
        c = self.config
        ls = self.losses(feats)
        return (
            c.w_start * ls["start"]
            + c.w_goal * ls["goal"]
            + c.w_collision * ls["collision"]
            + c.w_ground * ls["ground"]
            + c.w_reach * ls["reach"]
            + c.w_hold * ls["hold"]
            + c.w_facing * ls["facing"]
        )

    @torch.no_grad()
    def report(self, feats: torch.Tensor) -> dict[str, torch.Tensor]:
        """Per-sample figures: goal_error_m (max over goals), max_penetration_m of the boxes
        and collision_frame_ratio (frames whose boxes penetrate at all), both measured on the
        fixed `REPORT_BOX_GRID` points per box whatever grid the guidance uses."""
        b = feats.shape[0]
        out: dict[str, torch.Tensor] = {}
        if self.goals:
            err = [
                (feats[:, g.frame, g.joint, :3] - feats.new_tensor(g.position)).norm(dim=-1)
                for g in self.goals
            ]
            out["goal_error_m"] = torch.stack(err, -1).max(-1).values
        else:
            out["goal_error_m"] = feats.new_zeros(b)
        if self.env is not None and self.box_mlp is not None:
            d = self.box_sdf(feats, unit=self.report_unit)  # (B, N, 2, P), fixed grid
            pen = (-d).clamp_min(0)
            out["max_penetration_m"] = pen.amax((1, 2, 3))
            out["collision_frame_ratio"] = (pen.amax((2, 3)) > 0.0).float().mean(1)
        else:
            out["max_penetration_m"] = feats.new_zeros(b)
            out["collision_frame_ratio"] = feats.new_zeros(b)
        return out
