"""The two-stage pipeline: one object the worker, the CLI and the benchmarks call.

    pipe = Pipeline.load()                      # models loaded once, reused for many calls
    pipe.validate(scene, request)               # PipelineError with a reason, before sampling
    result = pipe.generate(scene, request, progress=..., cancel=...)

generate(): start + goals (world) -> canonical frame (start on the origin facing +Z) ->
suggestive path (A*) + BPS -> Stage 1 (guided, best-of-N) -> key joints resampled to the
requested length -> Stage 2 (ControlNet on the key joints, key-joint projection on each x_0)
-> optional IK polish -> FK ->
world -> metrics with the body model against the scene SDF -> motion JSON (DESIGN.md).

Length: Stage 1 runs at its trained N = 120 frames and its key-joint trajectory is resampled
in time to the requested length (30..360 frames): a reach is one movement whose duration the
caller picks, so slowing it keeps its path and goal; Stage 2 is fully convolutional and runs
at the requested length directly (padded to a multiple of 4).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import torch.nn.functional as F
from pydantic import BaseModel, ConfigDict, Field

from models.body import BodyModel, load_body
from models.environment import Environment, Frame, SceneEnvironment
from models.kinematics import fk
from models.metrics import COLLISION_DEPTH_M, foot_skating_ratio, penetration_per_frame
from models.rotations import matrix_to_6d, sixd_to_matrix, yaw_matrix
from models.scene.config import SceneConfig
from models.scene.errors import InvalidStart, SceneError, Unreachable
from models.scene.scene import Scene
from models.settings import ModelSettings, get_settings
from models.skeleton import JOINT_INDEX, JOINT_NAMES, PARENTS, SEGMENTS, shape_vector
from models.stage1.checkpoint import load_stage1, stage1_path
from models.stage1.guidance import Goal, GuidanceConfig, Objective
from models.stage1.keyjoints import ALL_KEY_JOINTS, TASK_KEY_JOINTS, key_joint_features
from models.stage1.pathfeatures import path_condition, scene_basis
from models.stage1.sampler import Stage1Sampler
from models.stage2.checkpoint import load_stage2, stage2_path
from models.stage2.collision import BodyCollision
from models.stage2.projection import ProjectionConfig
from models.stage2.sampler import Stage2Sampler
from models.startpose import START_POSE_PATH, leg_length, load_start_pose

FPS = 30
MAX_FRAMES = 360
MIN_FRAMES = 30
MAX_WALK_SPEED = 1.5  # m/s: a goal farther than this x duration + arm reach is refused
ARM_REACH_M = 0.9
GOAL_JOINT = {"reach": "right_wrist"}


# ----------------------------------------------------------------------------- request


class StartSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    position: list[float] = Field(
        ..., min_length=2, max_length=3,
        description="[x, z] or [x, y, z] on the floor (m); y is replaced by the floor height.",
        examples=[[0.0, 0.0, 0.0]],
    )  # fmt: skip
    facing_deg: float = Field(0.0, description="Yaw about +Y: 0 faces +Z, 90 faces +X.")
    pose_6d: list[list[float]] | None = Field(
        None, description="Optional initial pose: 22 local 6D rotations (root's yaw is "
        "replaced by facing_deg); default a relaxed standing pose.",
    )  # fmt: skip


class GoalSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    joint: str = Field(..., description="A key joint of the task.", examples=["right_wrist"])
    position: list[float] = Field(..., min_length=3, max_length=3, description="World (m).")
    frame: int | None = Field(None, ge=1, description="Frame index; null = the last frame.")


class BodySpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    height_m: float = Field(1.70, ge=1.2, le=2.2, description="Standing height (m).")
    segment_scales: dict[str, float] | None = Field(
        None, description=f"Per-segment length scales (0.8..1.25): {', '.join(SEGMENTS)}."
    )


class Options(BaseModel):
    model_config = ConfigDict(extra="forbid")
    stage1_steps: int = Field(15, ge=2, le=1000, description="Stage 1 denoising steps.")
    stage2_steps: int = Field(10, ge=2, le=1000, description="Stage 2 denoising steps.")
    sampler: Literal["ddim", "ddpm"] = Field("ddim", description="DDIM or (respaced) DDPM.")
    best_of: int = Field(4, ge=1, le=16, description="Stage 1 draws ranked per returned sample.")
    path_feature: bool = Field(True, description="Use the suggestive-path ControlNet branch.")
    collision_guidance: bool = Field(True, description="Use the collision guidance term.")
    projection: bool = Field(
        True, description="Stage 2 key-joint projection: IK on every x_0 estimate puts the "
        "key joints on Stage 1's and holds planted feet (models/stage2/projection.py).",
    )  # fmt: skip
    body_collision: bool = Field(
        True, description="Stage 2 body-scene collision guidance on the last steps "
        "(models/stage2/collision.py).",
    )  # fmt: skip
    polish: bool = Field(
        False, description="IK polish after sampling: gradient steps that put FK of the "
        "body on the Stage 1 key joints.",
    )  # fmt: skip
    guidance: GuidanceConfig = Field(default_factory=GuidanceConfig)


class JobRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    scene_id: str | None = Field(None, description="Scene resource id (content address).")
    task: Literal["reach", "climb", "contact", "sit"] = Field("reach")
    start: StartSpec
    goals: list[GoalSpec] = Field(..., min_length=1, max_length=8)
    body: BodySpec = Field(default_factory=BodySpec)
    frames: int = Field(120, ge=MIN_FRAMES, le=MAX_FRAMES, description="30 fps frames.")
    samples: int = Field(1, ge=1, le=8, description="Motions returned, best first.")
    seed: int = Field(0, ge=0, le=2**31 - 1)
    options: Options = Field(default_factory=Options)


class PipelineError(ValueError):
    """A request the pipeline refuses, with a field path and a reason a person can act on."""

    def __init__(self, code: str, detail: str, field: str | None = None) -> None:
        super().__init__(detail)
        self.code, self.detail, self.field = code, detail, field


class JobCanceled(RuntimeError):
    pass


@dataclass
class ProgressEvent:
    stage: str  # stage1 | stage2 | metrics
    step: int
    total: int
    preview: dict | None = None  # after Stage 1: {joint: [[x, y, z]] * frames} world


@dataclass
class Prepared:
    frame: Frame
    offsets: np.ndarray
    start_rot6d: torch.Tensor  # (22, 6) canonical
    start_root: torch.Tensor  # (3,) canonical
    goals: list[tuple[str, int, np.ndarray]]  # joint, frame (request timeline), world
    start_world: np.ndarray


@dataclass
class GenerateResult:
    motions: list[dict]
    seconds: dict[str, float]
    info: dict = field(default_factory=dict)


# ----------------------------------------------------------------------------- pipeline


class Pipeline:
    def __init__(self, stage1: dict, stage2, body: BodyModel, start_pose: dict,
                 scene_config: SceneConfig, threads: int | None = None) -> None:  # fmt: skip
        self.stage1 = stage1  # task -> Stage1Sampler
        self.stage2 = stage2
        self.body = body
        self.start_pose = start_pose
        self.scene_config = scene_config
        self.basis = scene_basis(scene_config)
        self.samples = body.sample_surface_points(1024, seed=3)
        self.threads = threads
        self.versions: dict = {}

    @classmethod
    def load(cls, settings: ModelSettings | None = None, threads: int | None = None,
             checkpoint_dir: Path | None = None) -> Pipeline:  # fmt: skip
        s = settings or get_settings()
        if threads:
            torch.set_num_threads(threads)
        folder = checkpoint_dir or s.checkpoint_dir
        stage1, versions = {}, {}
        for task in TASK_KEY_JOINTS:
            p = stage1_path(task, folder)
            if p.exists():
                model, box = load_stage1(p)
                stage1[task] = Stage1Sampler(model, box)
                versions[task] = _card_version(p)
        p2 = stage2_path(folder)
        stage2 = Stage2Sampler(load_stage2(p2))
        pose = load_start_pose(folder / START_POSE_PATH.name)
        pipe = cls(stage1, stage2, load_body(s.body_dir), pose, SceneConfig(), threads)
        pipe.versions = {"stage1": versions, "stage2": _card_version(p2)}
        return pipe

    @property
    def tasks(self) -> list[str]:
        return sorted(self.stage1)

    # ------------------------------------------------------------------ validation
    def validate(self, scene: Scene | Environment, req: JobRequest) -> Prepared:
        env = scene if isinstance(scene, Environment) else SceneEnvironment(scene)
        if req.task not in self.stage1:
            raise PipelineError("task_unavailable",
                                f"task {req.task!r} has no trained model yet; available: "
                                f"{', '.join(self.tasks)}", "task")  # fmt: skip
        joints = TASK_KEY_JOINTS[req.task]
        try:
            offsets = self.body.offsets_for_height(req.body.height_m, req.body.segment_scales)
        except ValueError as e:
            raise PipelineError("invalid_body", str(e), "body.segment_scales") from e
        for name, sc in (req.body.segment_scales or {}).items():
            if not 0.8 <= sc <= 1.25:
                raise PipelineError("invalid_body", f"segment scale {name}={sc} is outside "
                                    "0.8..1.25", f"body.segment_scales.{name}")  # fmt: skip
        try:
            start = np.asarray(env.validate_start(tuple(req.start.position)), dtype=np.float64)
        except SceneError as e:
            raise PipelineError(getattr(e, "reason", e.code) or e.code,
                                f"start: {e.detail}", "start.position") from e  # fmt: skip
        frame = Frame((float(start[0]), float(start[1]), float(start[2])),
                      math.radians(req.start.facing_deg))  # fmt: skip
        rot6d, root = self._start_pose(req, offsets)
        goals = []
        height = req.body.height_m
        for i, g in enumerate(req.goals):
            where = f"goals[{i}]"
            if g.joint not in joints:
                raise PipelineError("invalid_goal", f"{where}: joint {g.joint!r} is not a key "
                                    f"joint of {req.task} ({', '.join(joints)})",
                                    f"{where}.joint")  # fmt: skip
            f = req.frames - 1 if g.frame is None else g.frame
            if not 1 <= f <= req.frames - 1:
                raise PipelineError("invalid_goal", f"{where}: frame {f} is outside "
                                    f"1..{req.frames - 1}", f"{where}.frame")  # fmt: skip
            pos = np.asarray(g.position, dtype=np.float64)
            if not np.all(np.isfinite(pos)):
                raise PipelineError("invalid_goal", f"{where}: position is not finite",
                                    f"{where}.position")  # fmt: skip
            horiz = float(np.linalg.norm((pos - start)[[0, 2]]))
            limit = MAX_WALK_SPEED * f / FPS + ARM_REACH_M
            if horiz > limit:
                raise PipelineError("too_far", f"{where}: the goal is {horiz:.2f} m from the "
                                    f"start; in {f / FPS:.1f} s a person gets about {limit:.1f}"
                                    " m (give more frames)", f"{where}.position")  # fmt: skip
            goals.append((g.joint, f, pos))
        # the suggestive path of the task's goal joint is the reachability check
        gj = GOAL_JOINT.get(req.task)
        last = [g for g in goals if g[0] == gj]
        if last:
            jf = self._start_key_features(rot6d, root, offsets, (gj,))[0, 0, :3].numpy()
            try:
                env.end_effector_path(frame.to_world(jf.astype(np.float64)), last[-1][2], 120,
                                      height)  # fmt: skip
            except (Unreachable, InvalidStart) as e:
                i = next(k for k, g in enumerate(goals) if g is last[-1])
                raise PipelineError(e.reason or "unreachable", f"goals[{i}]: {e.detail}",
                                    f"goals[{i}].position") from e  # fmt: skip
        return Prepared(frame, offsets, rot6d, root, goals, start)

    def _start_pose(self, req: JobRequest, offsets: np.ndarray
                    ) -> tuple[torch.Tensor, torch.Tensor]:
        if req.start.pose_6d is not None:
            r = torch.tensor(req.start.pose_6d, dtype=torch.float32)
            if r.shape != (22, 6) or not torch.isfinite(r).all():
                raise PipelineError("invalid_start", "start.pose_6d must be 22 x 6 finite "
                                    "numbers", "start.pose_6d")  # fmt: skip
        else:
            r = torch.tensor(self.start_pose["rotations_6d"], dtype=torch.float32)
        m = sixd_to_matrix(r)
        # face +Z in the canonical frame: remove the root's yaw
        fwd = m[0, :, 2]
        yaw = torch.atan2(fwd[0], fwd[2])
        m = m.clone()
        m[0] = yaw_matrix(-yaw) @ m[0]
        h = self.start_pose["root_height_over_leg"] * leg_length(offsets)
        return matrix_to_6d(m), torch.tensor([0.0, h, 0.0])

    def _start_key_features(self, rot6d, root, offsets, joints) -> torch.Tensor:
        pos, grot = fk(sixd_to_matrix(rot6d)[None], root[None], torch.as_tensor(offsets).float())
        return key_joint_features(pos, grot, joints)  # (1, K, 9)

    # ------------------------------------------------------------------ generation
    def generate(self, scene: Scene | Environment, req: JobRequest,
                 progress: Callable[[ProgressEvent], None] | None = None,
                 cancel: Callable[[], bool] | None = None,
                 prepared: Prepared | None = None) -> GenerateResult:  # fmt: skip
        t_all = time.perf_counter()
        env = scene if isinstance(scene, Environment) else SceneEnvironment(scene)
        prep = prepared or self.validate(env, req)
        opt = req.options
        s1: Stage1Sampler = self.stage1[req.task]
        joints = s1.model.config.joints
        n1 = s1.model.config.frames
        frame, offsets = prep.frame, prep.offsets
        off_t = torch.as_tensor(offsets, dtype=torch.float32)
        shape = torch.from_numpy(shape_vector(offsets)).float()

        def report(stage: str):
            def cb(i: int, n: int) -> None:
                if cancel is not None and cancel():
                    raise JobCanceled("canceled")
                if progress is not None:
                    progress(ProgressEvent(stage, i, n))
            return cb

        # ---- Stage 1
        t0 = time.perf_counter()
        start_feats = self._start_key_features(prep.start_rot6d, prep.start_root, offsets,
                                               joints)[0]  # (K, 9)  # fmt: skip
        goals = [Goal(joints.index(j), _to_stage1_frame(f, req.frames, n1),
                      frame.to_canonical(p)) for j, f, p in prep.goals]  # fmt: skip
        guidance = opt.guidance.model_copy(update={"collision": opt.collision_guidance})
        objective = Objective(guidance, env, frame, s1.box_mlp, shape, start_feats, goals)
        hint = None
        gj = GOAL_JOINT.get(req.task)
        path_info: dict = {}
        if opt.path_feature and gj is not None:
            g_last = [g for g in goals if joints[g.joint] == gj]
            if g_last:
                k = joints.index(gj)
                cond = path_condition(env, frame, start_feats[k, :3].numpy().astype(np.float64),
                                      g_last[-1].position, n1, self.basis,
                                      self.scene_config.bps_path_samples,
                                      req.body.height_m)  # fmt: skip
                hint = s1.model.hint(torch.from_numpy(cond.path)[None],
                                     torch.from_numpy(cond.bps)[None])  # fmt: skip
                path_info = {"path": frame.to_world(cond.path.astype(np.float64)).tolist()}
        n_draw = max(req.samples, opt.best_of)
        res1 = s1.sample(objective, n1, n_draw, opt.stage1_steps, opt.sampler, hint,
                         req.seed, report("stage1"))  # fmt: skip
        keep = res1.order[: req.samples]
        kf = res1.features[keep]  # (S, n1, K, 9)
        kf = _resample_features(kf, req.frames)
        t_s1 = time.perf_counter() - t0
        if progress is not None:
            best = kf[0]
            preview = {j: frame.to_world(best[:, i, :3].numpy().astype(np.float64)).round(4)
                       .tolist() for i, j in enumerate(joints)}  # fmt: skip
            progress(ProgressEvent("stage1", opt.stage1_steps, opt.stage1_steps, preview))

        # ---- Stage 2
        t0 = time.perf_counter()
        full = torch.zeros(len(keep), req.frames, len(ALL_KEY_JOINTS), 9)
        mask = torch.zeros(len(ALL_KEY_JOINTS))
        for i, j in enumerate(joints):
            full[:, :, ALL_KEY_JOINTS.index(j)] = kf[:, :, i]
            mask[ALL_KEY_JOINTS.index(j)] = 1.0
        res2 = self.stage2.sample(shape, off_t, req.frames, full, mask, len(keep),
                                  opt.stage2_steps, opt.sampler, req.seed + 1,
                                  projection=ProjectionConfig() if opt.projection else None,
                                  collision=BodyCollision(env, frame, self.body, self.samples)
                                  if opt.body_collision else None,
                                  start=(prep.start_rot6d, prep.start_root),
                                  progress=report("stage2"))  # fmt: skip
        rot6d, root = res2.rot6d, res2.root
        if opt.polish:
            rot6d, root = polish(rot6d, root, off_t, kf, joints)
        t_s2 = time.perf_counter() - t0

        # ---- metrics + JSON
        t0 = time.perf_counter()
        motions = []
        for s in range(len(keep)):
            motions.append(self._motion_json(env, frame, rot6d[s], root[s], off_t, kf[s],
                                             joints, prep, req, s))  # fmt: skip
            if progress is not None:
                progress(ProgressEvent("metrics", s + 1, len(keep)))
        t_m = time.perf_counter() - t0
        total = time.perf_counter() - t_all
        seconds = {"stage1": round(t_s1, 4), "stage2": round(t_s2, 4), "metrics": round(t_m, 4),
                   "total": round(total, 4)}  # fmt: skip
        for m in motions:
            m["metrics"]["seconds"] = seconds
            m["suggestive_path"] = path_info.get("path")
        return GenerateResult(motions, seconds, {"stage1_report": {
            k: v[keep].tolist() for k, v in res1.report.items()}})  # fmt: skip

    def _motion_json(self, env: Environment, frame: Frame, rot6d: torch.Tensor,
                     root: torch.Tensor, offsets: torch.Tensor, kf: torch.Tensor,
                     joints: tuple[str, ...], prep: Prepared, req: JobRequest,
                     index: int) -> dict:  # fmt: skip
        rot = sixd_to_matrix(rot6d)
        pos_c, _ = fk(rot, root, offsets)
        pos_w = frame.to_world(pos_c.numpy().astype(np.float64))
        # world rotations: the root's global rotation turns by the frame's yaw
        ry = frame.rotation_torch(rot.dtype)
        rot_w = rot.clone()
        rot_w[:, 0] = ry @ rot[:, 0]
        root_w = frame.to_world(root.numpy().astype(np.float64))
        pen = penetration_per_frame(env, frame, self.body, self.samples, rot6d, root, offsets)
        dists = [float(np.linalg.norm(pos_w[f, JOINT_INDEX[j]] - p)) for j, f, p in prep.goals]
        return {
            "fps": FPS,
            "joint_names": list(JOINT_NAMES),
            "parents": list(PARENTS),
            "frames": int(req.frames),
            "positions": pos_w.round(5).tolist(),
            "rotations_6d": matrix_to_6d(rot_w).numpy().round(6).tolist(),
            "root_translation": root_w.round(5).tolist(),
            "offsets": offsets.numpy().round(6).tolist(),
            "body": req.body.model_dump(),
            "goals": [{"joint": j, "position": p.tolist(), "frame": f} for j, f, p in prep.goals],
            "key_joints": {
                j: frame.to_world(kf[:, i, :3].numpy().astype(np.float64)).round(5).tolist()
                for i, j in enumerate(joints)
            },
            "metrics": {
                "dist_to_goal_m": [round(d, 4) for d in dists],
                "max_penetration_m": round(float(pen.max()), 4),
                "collision_frame_ratio": round(float((pen > COLLISION_DEPTH_M).mean()), 4),
                "foot_skating_ratio": round(foot_skating_ratio(pos_w, env.floor_y), 4),
            },
            "seed": int(req.seed),
            "sample": index,
            "task": req.task,
            "model_versions": self.versions,
        }


def _card_version(path: Path) -> str:
    """`name@commit[:8]` from a checkpoint's JSON card (the file name alone without one)."""
    card = path.with_suffix(".json")
    if card.exists():
        import json

        commit = json.loads(card.read_text()).get("commit", "")
        return f"{path.name}@{commit[:8]}"
    return path.name


def _to_stage1_frame(f: int, frames: int, n1: int) -> int:
    return round(f * (n1 - 1) / (frames - 1))


def _resample_features(kf: torch.Tensor, frames: int) -> torch.Tensor:
    """Time-resample key-joint features (S, n, K, 9) to `frames` (positions linearly, 6D
    linearly then re-orthonormalized)."""
    s, n, k, c = kf.shape
    if n == frames:
        return kf
    x = kf.permute(0, 2, 3, 1).reshape(s, k * c, n)
    x = F.interpolate(x, size=frames, mode="linear", align_corners=True)
    x = x.reshape(s, k, c, frames).permute(0, 3, 1, 2)
    rot = matrix_to_6d(sixd_to_matrix(x[..., 3:]))
    return torch.cat([x[..., :3], rot], dim=-1)


def polish(rot6d: torch.Tensor, root: torch.Tensor, offsets: torch.Tensor, kf: torch.Tensor,
           joints: tuple[str, ...], steps: int = 40, lr: float = 0.01
           ) -> tuple[torch.Tensor, torch.Tensor]:
    """IK polish: Adam steps on the 6D rotations and root so that FK puts the key joints on
    Stage 1's trajectory, with a penalty on departing from the sampled motion (strong on the
    root, so that the arms and spine do the work and the feet stay planted)."""
    ids = [JOINT_INDEX[j] for j in joints]
    r = rot6d.clone().requires_grad_(True)
    t = root.clone().requires_grad_(True)
    opt = torch.optim.Adam([r, t], lr=lr)
    target = kf[..., :3]
    for _ in range(steps):
        with torch.enable_grad():
            pos, _ = fk(sixd_to_matrix(r), t, offsets)
            loss = ((pos[..., ids, :] - target).square().sum(-1).mean()
                    + 0.1 * (r - rot6d).square().mean() + 10.0 * (t - root).square().mean())
            opt.zero_grad()
            loss.backward()
        opt.step()
    return r.detach(), t.detach()
