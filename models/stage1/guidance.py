"""Sampling-time guidance for Stage 1 (paper eqs. 1-3), as per-sample losses on the x_0
estimate's key-joint features (B, N, K, 9) in the canonical frame.

  L_start = sum_k || x_0[0, k] - s_k ||^2                        (eq. 1: the start state)
  L_goal  = sum_g || p_{j_g}(f_g) - g ||^2                        (eq. 2: any joint, any frame)
  L_coll  = mean_f sum_{b, p} relu(m - SDF(T(box_{f,b}(p))))^2    (eq. 3, smoothed)

The paper's collision term counts points inside obstacles with an indicator, which has no
gradient; here each point sampled in the two body boxes (predicted by the box MLP from the key
joints) pays the squared penetration depth beyond a margin m, which is C^1 and zero when the
boxes are clear. SDF is the scene's (world), T maps canonical points to the world.
Every weight and schedule is in `GuidanceConfig`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from pydantic import BaseModel, Field

from models.body import BodyBoxes, box_points, unit_box_grid
from models.environment import Environment, Frame
from models.stage1.boxmlp import BoxMLP

# points per box axis where box penetration is measured (report, ranking, benchmarks)
REPORT_BOX_GRID = 3


class GuidanceConfig(BaseModel):
    """Guidance weights and schedules (defaults are the benchmarked configuration)."""

    w_start: float = Field(1.0, description="Weight of the start term (eq. 1).")
    w_goal: float = Field(4.0, description="Weight of the goal term (eq. 2).")
    w_collision: float = Field(20.0, description="Weight of the collision term (eq. 3).")
    collision: bool = Field(True, description="Use the collision term at all.")
    margin_m: float = Field(0.01, description="Penetration margin m of the collision term.")
    box_grid: int = Field(3, description="Points per box axis (3 -> 27 points per box).")
    scale: float = Field(0.5, description="Step size of the x_0 correction (normalized units).")
    max_step: float = Field(0.5, description="Clip on the x_0 correction's per-entry size.")
    through_denoiser: bool = Field(
        True, description="Guidance gradient through the denoiser (d L / d x_t, the "
        "paper's); off: d L / d x_0 on the estimate itself (no backward pass).",
    )  # fmt: skip
    guide_after: float = Field(
        0.0, description="Fraction of the denoising steps run before guidance starts."
    )
    refine_steps: int = Field(
        10, description="Gradient steps on the final x_0 (no network), with smoothness."
    )
    refine_lr: float = Field(0.02, description="Step size (m) of the final refinement.")
    smooth_sigma: float = Field(
        2.5, ge=0.0, le=10.0, description="Gaussian low-pass (frames) of the final x_0 before "
        "the refinement (0: off)."
    )
    w_smooth: float = Field(50.0, description="Acceleration penalty of the refinement.")
    impute: bool = Field(True, description="Overwrite the start frame of x_0 with the start.")
    condition_on_goals: bool = Field(
        True, description="Also give the goals to the denoiser's inpainting condition."
    )
    collision_frame_stride: int = Field(
        2, ge=1, description="Guide the collision term on every k-th frame."
    )
    rank_w_penetration: float = Field(
        2.0, description="Best-of-N score: goal error (m) + this x max penetration (m)."
    )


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
    unit: torch.Tensor = field(init=False)

    def __post_init__(self) -> None:
        self.unit = torch.as_tensor(unit_box_grid(self.config.box_grid), dtype=torch.float32)
        self.report_unit = torch.as_tensor(unit_box_grid(REPORT_BOX_GRID), dtype=torch.float32)

    def boxes(self, feats: torch.Tensor) -> BodyBoxes:
        return self.box_mlp(feats, self.shape)

    def box_sdf(self, feats: torch.Tensor, stride: int = 1, unit: torch.Tensor | None = None
                ) -> torch.Tensor:  # fmt: skip
        """(B, N / stride, 2, P) scene SDF at points sampled in the predicted boxes (the
        guidance grid unless `unit` is given)."""
        grid = self.unit if unit is None else unit
        pts = box_points(self.boxes(feats[:, ::stride]), grid)  # (B, N', 2, P, 3)
        return self.env.sdf(self.frame.to_world_torch(pts))

    def losses(self, feats: torch.Tensor) -> dict[str, torch.Tensor]:
        """Per-sample losses (B,) for features (B, N, K, 9)."""
        b = feats.shape[0]
        zero = feats.new_zeros(b)
        out = {"start": zero, "goal": zero, "collision": zero}
        if self.start is not None:
            out["start"] = (feats[:, 0] - self.start).square().sum((-1, -2))
        if self.goals:
            err = [(feats[:, g.frame, g.joint, :3] - feats.new_tensor(g.position)).square().sum(-1)
                   for g in self.goals]  # fmt: skip
            out["goal"] = torch.stack(err, -1).sum(-1)
        if self.config.collision and self.env is not None and self.box_mlp is not None:
            d = self.box_sdf(feats, self.config.collision_frame_stride)
            pen = (self.config.margin_m - d).clamp_min(0).square()
            out["collision"] = pen.sum((2, 3)).mean(1)  # summed over box points, per frame
        return out

    def total(self, feats: torch.Tensor) -> torch.Tensor:
        c = self.config
        ls = self.losses(feats)
        return (c.w_start * ls["start"] + c.w_goal * ls["goal"]
                + c.w_collision * ls["collision"])  # fmt: skip

    @torch.no_grad()
    def report(self, feats: torch.Tensor) -> dict[str, torch.Tensor]:
        """Per-sample figures: goal_error_m (max over goals), max_penetration_m of the boxes
        and collision_frame_ratio (frames whose boxes penetrate at all), both measured on the
        fixed `REPORT_BOX_GRID` points per box whatever grid the guidance uses."""
        b = feats.shape[0]
        out: dict[str, torch.Tensor] = {}
        if self.goals:
            err = [(feats[:, g.frame, g.joint, :3] - feats.new_tensor(g.position)).norm(dim=-1)
                   for g in self.goals]  # fmt: skip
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
