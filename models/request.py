"""What a caller sends and gets back: the job request, its refusals and the motion it returns.

Importable without torch (the service validates requests with it and never loads the models):
`JobRequest` and its parts, `GuidanceConfig` (Stage 1's guidance weights, a request option),
`PipelineError`, the frame limits, and `Motion`, the typed shape of motion.json
(shared/DESIGN.md, docs/motion-format.md).
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from models.skeleton import SEGMENTS
from models.tasks import TASKS, TaskName

FPS = 30
MAX_FRAMES = 360
MIN_FRAMES = 30


class GuidanceConfig(BaseModel):
    """Stage 1 guidance weights and schedules (defaults are the benchmarked configuration)."""

    w_start: float = Field(1.0, description="Weight of the start term (eq. 1).")
    w_goal: float = Field(4.0, description="Weight of the goal term (eq. 2).")
    w_collision: float = Field(60.0, description="Weight of the collision term (eq. 3).")
    collision: bool = Field(True, description="Use the collision term at all.")
    margin_m: float = Field(0.03, description="Penetration margin m of the collision term.")
    box_grid: int = Field(3, description="Points per box axis (3 -> 27 points per box).")
    scale: float = Field(0.5, description="Step size of the x_0 correction (normalized units).")
    max_step: float = Field(0.5, description="Clip on the x_0 correction's per-entry size.")
    through_denoiser: bool = Field(
        True,
        description="Guidance gradient through the denoiser (d L / d x_t, the "
        "paper's); off: d L / d x_0 on the estimate itself (no backward pass).",
    )
    control_gradient: bool = Field(
        True,
        description="With `through_denoiser`, the gradient also through the suggestive-path "
        "ControlNet branch; off: its residuals are constants to the backward pass (a "
        "cheaper backward, through the base U-Net only).",
    )
    guide_after: float = Field(
        0.0, description="Fraction of the denoising steps run before guidance starts."
    )
    refine_steps: int = Field(
        10, description="Gradient steps on the final x_0 (no network), with smoothness."
    )
    refine_lr: float = Field(0.02, description="Step size (m) of the final refinement.")
    smooth_sigma: float = Field(
        2.5,
        ge=0.0,
        le=10.0,
        description="Gaussian low-pass (frames) of the final x_0 before the refinement (0: off).",
    )
    w_smooth: float = Field(50.0, description="Acceleration penalty of the refinement.")
    impute: bool = Field(True, description="Overwrite the start frame of x_0 with the start.")
    condition_on_goals: bool = Field(
        True, description="Also give the goals to the denoiser's inpainting condition."
    )
    w_ground: float = Field(
        50.0,
        description="Weight of the grounding term: the pelvis key joint no higher than "
        "the standing start's pelvis plus `ground_rise_m` (the body reaches up with its arm and "
        "on its toes; it does not levitate).",
    )
    ground_drop_m: float = Field(
        0.35,
        ge=0.0,
        le=1.5,
        description="How far the pelvis may sink below its standing "
        "height (a crouch; lower is a kneel, with a knee through the floor on the way).",
    )
    ground_rise_m: float = Field(
        0.06,
        ge=0.0,
        le=0.5,
        description="How far the pelvis may rise above its standing height (rising on the toes).",
    )
    w_reach: float = Field(
        50.0,
        description="Weight of the reach term: each guided wrist within `reach_horizontal_m` "
        "of the pelvis horizontally (the body walks up to a goal instead of leaving it to "
        "an arm that cannot get there).",
    )
    reach_horizontal_m: float = Field(
        0.65,
        ge=0.3,
        le=1.2,
        description="Horizontal wrist-pelvis distance the reach term allows, for a 1.70 m "
        "body (scaled by height).",
    )
    snap_frames: int = Field(
        20,
        ge=0,
        le=120,
        description="Stage 1 frames over which a goal joint's remaining miss is faded onto "
        "its goal after sampling (0: off).",
    )
    snap_max_m: float = Field(
        0.25, ge=0.0, le=1.0, description="Largest miss the snap carries onto the goal (m)."
    )
    w_hold: float = Field(
        50.0,
        description="Climb: weight of the hold term: in every frame a hand and a foot "
        "within `hold_m` of the scene (holds, wall or floor: the climber hangs on).",
    )
    hold_m: float = Field(
        0.08, ge=0.0, le=0.5, description="Climb: a limb this close to the scene holds on (m)."
    )
    w_facing: float = Field(
        20.0,
        description="Sit: weight of the facing term: with both hands given, the pelvis ends "
        "facing away from the line between them (the left hand on the body's left).",
    )
    collision_frame_stride: int = Field(
        2, ge=1, description="Guide the collision term on every k-th frame."
    )
    rank_w_penetration: float = Field(
        2.0, description="Best-of-N score: goal error (m) + this x max penetration (m)."
    )


class StartSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    position: list[float] = Field(
        ...,
        min_length=2,
        max_length=3,
        description="[x, z] or [x, y, z] on the floor (m); y is replaced by the floor height.",
        examples=[[0.0, 0.0, 0.0]],
    )
    facing_deg: float = Field(0.0, description="Yaw about +Y: 0 faces +Z, 90 faces +X.")
    pose_6d: list[list[float]] | None = Field(
        None,
        description="Optional initial pose: 22 local 6D rotations (root's yaw is "
        "replaced by facing_deg); default a relaxed standing pose.",
    )


class GoalSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    joint: str = Field(..., description="A key joint of the task.", examples=["right_wrist"])
    position: list[float] = Field(..., min_length=3, max_length=3, description="World (m).")
    frame: int | None = Field(
        None,
        ge=0,
        description="Frame index; null = the last frame. Frame 0 only where the task's goals "
        "apply at the first frame (climb).",
    )


class BodySpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    height_m: float = Field(1.70, ge=1.2, le=2.2, description="Standing height (m).")
    segment_scales: dict[str, float] | None = Field(
        None, description=f"Per-segment length scales (0.8..1.25): {', '.join(SEGMENTS)}."
    )


class Options(BaseModel):
    model_config = ConfigDict(extra="forbid")
    stage1_steps: int | None = Field(
        None,
        ge=2,
        le=1000,
        description="Stage 1 denoising steps; null: the task's default (`GET /v1/tasks`: "
        "`stage1_steps`: 6 for reach, 8 for sit, 15 for contact and climb).",
    )
    distilled: bool = Field(
        False,
        description="Use the Stage 1 model distilled for `stage1_steps` DDIM steps where one "
        "is installed (`stage1_steps=8` for reach: slower than the full model at the reach "
        "default of 6 steps and less often successful; docs/performance.md); off: the task's "
        "full model at any steps.",
    )
    stage2_steps: int = Field(10, ge=2, le=1000, description="Stage 2 denoising steps.")
    sampler: Literal["ddim", "ddpm", "dpmpp"] = Field(
        "ddim",
        description="DDIM, (respaced) DDPM or DPM-Solver++(2M) (`dpmpp`, Lu et al. 2022), "
        "for both stages unless `stage2_sampler` is given.",
    )
    stage2_sampler: Literal["ddim", "ddpm", "dpmpp"] | None = Field(
        None,
        description="Stage 2's sampler; null: `sampler`. (`dpmpp` at `stage2_steps=8`: 0.97x "
        "of a reach at the defaults' success and FID on the reach benchmarks, but contact "
        "misses more goals and climb moves more abruptly; docs/performance.md.)",
    )
    best_of: int = Field(4, ge=1, le=16, description="Stage 1 draws ranked per returned sample.")
    path_feature: bool = Field(True, description="Use the suggestive-path ControlNet branch.")
    collision_guidance: bool = Field(True, description="Use the collision guidance term.")
    projection: bool = Field(
        True,
        description="Stage 2 key-joint projection: IK on every x_0 estimate puts the "
        "key joints on Stage 1's and holds planted feet (models/stage2/projection.py).",
    )
    body_collision: bool = Field(
        True,
        description="Stage 2 body-scene collision guidance on the last steps "
        "(models/stage2/collision.py).",
    )
    grounding: bool = Field(
        True,
        description="Feet on the floor, measured on the skinned mesh: no foot vertex "
        "below it, and a foot on it in every frame (models/stage2/grounding.py).",
    )
    smoothing_sigma: float = Field(
        3.0,
        ge=0.0,
        le=10.0,
        description="Temporal low-pass (frames) of the body's joint rotations on Stage 2's "
        "last step, before the final body-collision push, key joints kept by IK "
        "(models/stage2/smoothing.py); 0: off.",
    )
    polish: bool = Field(
        False,
        description="IK polish after sampling: gradient steps that put FK of the "
        "body on the Stage 1 key joints.",
    )
    guidance: GuidanceConfig = Field(default_factory=GuidanceConfig)


class JobRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    scene_id: str | None = Field(None, description="Scene resource id (content address).")
    task: TaskName = Field("reach")
    start: StartSpec | None = Field(
        None,
        description="Where the body starts. Required by every task but climb, whose start "
        "pose is solved from its frame-0 goals (and which refuses a start).",
    )
    goals: list[GoalSpec] = Field(..., min_length=1, max_length=8)
    body: BodySpec = Field(default_factory=BodySpec)
    frames: int = Field(120, ge=MIN_FRAMES, le=MAX_FRAMES, description="30 fps frames.")
    samples: int = Field(1, ge=1, le=8, description="Motions returned, best first.")
    seed: int = Field(0, ge=0, le=2**31 - 1)
    options: Options = Field(default_factory=Options)

    @property
    def stage1_steps(self) -> int:
        """Stage 1's denoising steps: the request's, else the task's default."""
        return self.options.stage1_steps or TASKS[self.task].stage1_steps


class PipelineError(ValueError):
    """A request the pipeline refuses, with a field path and a reason a person can act on."""

    def __init__(self, code: str, detail: str, field: str | None = None) -> None:
        super().__init__(detail)
        self.code, self.detail, self.field = code, detail, field


class JobCanceled(RuntimeError):
    pass


# ----------------------------------------------------------------------------- motion.json

Vec3 = list[float]


class MotionGoal(BaseModel):
    joint: str = Field(..., description="Joint name (`joint_names`).")
    position: Vec3 = Field(..., description="World position (m).")
    frame: int = Field(..., description="Frame index the goal applies to.")


class MotionMetrics(BaseModel):
    dist_to_goal_m: list[float] = Field(
        ..., description="Per goal: distance (m) of its joint from the goal at its frame."
    )
    max_penetration_m: float = Field(
        ...,
        description="Deepest vertex of the skinned body inside the scene's exact geometry "
        "or below the floor (m), over all frames.",
    )
    collision_frame_ratio: float = Field(
        ..., description="Share of frames with a vertex more than 5 cm inside the scene."
    )
    grid_max_penetration_m: float = Field(
        ..., description="max_penetration_m as the SDF grid that guidance uses sees it."
    )
    below_floor_m: float = Field(..., description="Deepest vertex below the floor (m).")
    unsupported_frame_ratio: float = Field(
        ..., description="Share of frames with neither foot within 3 cm of the floor."
    )
    max_hover_m: float = Field(
        ..., description="Highest the body's lowest vertex gets above the floor (m)."
    )
    start_sole_m: float = Field(
        ..., description="Lowest vertex above the floor at frame 0 (m): 0 is standing on it."
    )
    grounded: bool = Field(
        ..., description="unsupported_frame_ratio <= 0.05 and below_floor_m <= 0.02."
    )
    foot_skating_ratio: float = Field(
        ..., description="Share of frames in which a foot near the floor slides."
    )
    seconds: dict[str, float] = Field(
        default_factory=dict, description="Wall seconds by stage: stage1, stage2, metrics, total."
    )
    warnings: list[str] = Field(
        default_factory=list,
        description="In words, what falls short: a goal missed by over 10 cm, the body over 4 cm "
        "inside the scene, feet off or below the floor (every task but climb). Empty: none.",
    )


class Motion(BaseModel):
    """One motion of a job's result (motion.json), world frame, +Y up, meters, 30 fps."""

    fps: int = Field(FPS, description="Frames per second.")
    joint_names: list[str] = Field(..., description="22 joints, SMPL order.")
    parents: list[int] = Field(..., description="Parent index per joint (-1 for the root).")
    frames: int = Field(..., description="Number of frames F.")
    positions: list[list[Vec3]] = Field(..., description="[F][22][3] global joint positions.")
    rotations_6d: list[list[list[float]]] = Field(
        ..., description="[F][22][6] local rotations in 6D (the root's is global)."
    )
    root_translation: list[Vec3] = Field(..., description="[F][3] pelvis translation.")
    offsets: list[Vec3] = Field(..., description="[22][3] rest offsets from the parent (m).")
    body: BodySpec = Field(..., description="The body the motion was made for.")
    goals: list[MotionGoal] = Field(..., description="The request's goals, frames resolved.")
    key_joints: dict[str, list[Vec3]] = Field(
        ..., description="Stage 1's key-joint trajectories: name -> [F][3] world positions."
    )
    metrics: MotionMetrics
    seed: int
    sample: int = Field(..., description="Index of this motion among the job's samples.")
    task: TaskName
    model_versions: dict = Field(
        default_factory=dict, description="Checkpoint names and commits that made it."
    )
    suggestive_path: list[Vec3] | None = Field(
        None, description="The A* path of the task's goal joint (world), when one was used."
    )
