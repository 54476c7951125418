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
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from models.body.model import BodyModel, load_body
from models.climb_start import (
    CLIMB_POSES_PATH,
    GRIP_RADIUS_M,
    load_climb_poses,
    solve_climb_start,
)
from models.climb_start import MAX_MISS_M as CLIMB_MAX_MISS_M
from models.climb_start import MAX_PENETRATION_M as CLIMB_MAX_PENETRATION_M
from models.data.climb import LIMBS
from models.environment import Environment, Frame, SceneEnvironment
from models.kinematics import fk
from models.motion_json import motion_json
from models.polish import polish
from models.request import FPS, GuidanceConfig, JobCanceled, JobRequest, PipelineError
from models.rotations import matrix_to_6d, sixd_to_matrix, yaw_matrix
from models.scene.config import SceneConfig
from models.scene.errors import InvalidStart, SceneError, Unreachable
from models.scene.scene import Scene
from models.settings import ModelSettings, get_settings
from models.skeleton import FEET, shape_vector
from models.stage1.checkpoint import load_stage1, stage1_path
from models.stage1.guidance import Goal, Objective
from models.stage1.keyjoints import key_joint_features
from models.stage1.pathfeatures import path_condition, scene_basis
from models.stage1.sampler import Stage1Sampler
from models.stage2.checkpoint import load_stage2, stage2_path
from models.stage2.collision import BodyCollision
from models.stage2.grounding import foot_vertex_ids, ground_feet
from models.stage2.projection import FLOOR_CLEARANCE_M, ProjectionConfig
from models.stage2.sampler import Stage2Sampler
from models.startpose import START_POSE_PATH, load_start_pose
from models.tasks import ALL_KEY_JOINTS, GOAL_JOINT, TASK_KEY_JOINTS, TASKS

MAX_WALK_SPEED = 1.5  # m/s: a goal farther than this x duration + arm reach is refused
ARM_REACH_M = 0.9
CLIMB_LIMB_SPEED = 1.0  # m/s: a limb moving farther than this x duration + slack is refused
CLIMB_LIMB_SLACK_M = 0.3
CLIMB_GOAL_DEPTH_M = 0.05  # a hold goal deeper than this inside the scene is refused
CLIMB_PUSH_MARGIN_M, CLIMB_PUSH_STEP_M = 0.03, 0.06  # the climb start's push out of the scene
# a climber's pelvis within 0.6 m (horizontally) of its hands' and feet's centroid and between
# the lowest limb + 5 cm and the highest + 30 cm (captured climbs: 99 % within 0.56 m, 99 %
# above the lowest limb + 13 cm, never more than 26 cm above the highest)
CLIMB_ROOT_NEAR = (0.6, 0.05, 0.30)
CLIMB_IK_STEP_M = 0.10  # Stage 2's projection: a climb's IK steps at most this far per iteration


class LazyStage1(Mapping):
    """task -> Stage1Sampler, each checkpoint loaded on its task's first use (a worker that
    serves reaches does not pay for the other tasks' models at start-up); thread-safe."""

    def __init__(self, paths: dict[str, Path]) -> None:
        self._paths = paths
        self._loaded: dict[str, Stage1Sampler] = {}
        self._lock = threading.Lock()

    def __getitem__(self, task: str) -> Stage1Sampler:
        if task not in self._loaded:
            with self._lock:
                if task not in self._loaded:
                    model, box = load_stage1(self._paths[task])
                    self._loaded[task] = Stage1Sampler(model, box)
        return self._loaded[task]

    def __iter__(self):
        return iter(self._paths)

    def __len__(self) -> int:
        return len(self._paths)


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
    sole_clearance: tuple[float, float, float, float] = FLOOR_CLEARANCE_M  # FEET, this body


@dataclass
class GenerateResult:
    motions: list[dict]
    seconds: dict[str, float]
    info: dict = field(default_factory=dict)


# ----------------------------------------------------------------------------- pipeline


class Pipeline:
    def __init__(
        self,
        stage1: Mapping,
        stage2,
        body: BodyModel,
        start_pose: dict,
        scene_config: SceneConfig,
        threads: int | None = None,
    ) -> None:
        self.stage1 = stage1  # task -> Stage1Sampler
        self.stage2 = stage2
        self.body = body
        self.start_pose = start_pose
        self.scene_config = scene_config
        self.basis = scene_basis(scene_config)
        self.samples = body.sample_surface_points(1024, seed=3)
        self._foot_vertices = foot_vertex_ids(body)
        self.threads = threads
        self.versions: dict = {}
        self.climb_poses: torch.Tensor | None = None  # the climb start's pose library

    @classmethod
    def load(
        cls,
        settings: ModelSettings | None = None,
        threads: int | None = None,
        checkpoint_dir: Path | None = None,
    ) -> Pipeline:
        s = settings or get_settings()
        if threads:
            torch.set_num_threads(threads)
        folder = checkpoint_dir or s.checkpoint_dir
        paths = {t: stage1_path(t, folder) for t in TASK_KEY_JOINTS}
        paths = {t: p for t, p in paths.items() if p.exists()}
        stage1 = LazyStage1(paths)
        versions = {t: _card_version(p) for t, p in paths.items()}
        p2 = stage2_path(folder)
        stage2 = Stage2Sampler(load_stage2(p2))
        pose = load_start_pose(folder / START_POSE_PATH.name)
        pipe = cls(stage1, stage2, load_body(s.body_dir), pose, SceneConfig(), threads)
        if "climb" in stage1:
            pipe.climb_poses = load_climb_poses(folder / CLIMB_POSES_PATH.name)
        pipe.versions = {"stage1": versions, "stage2": _card_version(p2)}
        return pipe

    @property
    def tasks(self) -> list[str]:
        return sorted(self.stage1)

    # ------------------------------------------------------------------ validation
    def validate(self, scene: Scene | Environment, req: JobRequest) -> Prepared:
        env = scene if isinstance(scene, Environment) else SceneEnvironment(scene)
        if req.task not in self.stage1:
            raise PipelineError(
                "task_unavailable",
                f"task {req.task!r} has no trained model yet; available: {', '.join(self.tasks)}",
                "task",
            )
        joints = TASK_KEY_JOINTS[req.task]
        try:
            offsets = self.body.offsets_for_height(req.body.height_m, req.body.segment_scales)
        except ValueError as e:
            raise PipelineError("invalid_body", str(e), "body.segment_scales") from e
        for name, sc in (req.body.segment_scales or {}).items():
            if not 0.8 <= sc <= 1.25:
                raise PipelineError(
                    "invalid_body",
                    f"segment scale {name}={sc} is outside 0.8..1.25",
                    f"body.segment_scales.{name}",
                )
        goals = self._parse_goals(req, joints)
        if req.task == "climb":
            if req.start is not None:
                raise PipelineError(
                    "invalid_start",
                    "a climb starts on its frame-0 holds: its start pose is solved from the "
                    "frame-0 goals; leave start out",
                    "start",
                )
            self._check_climb(env, req, offsets, goals)
            frame, rot6d, root, start = self._climb_start(env, req, offsets, goals)
            clearance = self._sole_height(sixd_to_matrix(rot6d), offsets)[1]
            return Prepared(frame, offsets, rot6d, root, goals, start, clearance)
        if req.start is None:
            raise PipelineError("invalid_start", f"task {req.task} needs a start", "start")
        try:
            start = np.asarray(env.validate_start(tuple(req.start.position)), dtype=np.float64)
        except SceneError as e:
            raise PipelineError(
                getattr(e, "reason", e.code) or e.code, f"start: {e.detail}", "start.position"
            ) from e
        frame = Frame(
            (float(start[0]), float(start[1]), float(start[2])), math.radians(req.start.facing_deg)
        )
        rot6d, root = self._start_pose(req, offsets)
        clearance = self._sole_height(sixd_to_matrix(rot6d), offsets)[1]
        height = req.body.height_m
        for i, (_, f, pos) in enumerate(goals):
            where = f"goals[{i}]"
            horiz = float(np.linalg.norm((pos - start)[[0, 2]]))
            limit = MAX_WALK_SPEED * f / FPS + ARM_REACH_M
            if horiz > limit:
                raise PipelineError(
                    "too_far",
                    f"{where}: the goal is {horiz:.2f} m from the "
                    f"start; in {f / FPS:.1f} s a person gets about {limit:.1f}"
                    " m (give more frames)",
                    f"{where}.position",
                )
        # the suggestive path of the task's goal joint is the reachability check; a task
        # without one (contact) checks every goal from its joint's start position
        gj = GOAL_JOINT.get(req.task)
        last = [g for g in goals if g[0] == gj]
        check = last[-1:] if gj is not None else goals
        for goal in check:
            jf = self._start_key_features(rot6d, root, offsets, (goal[0],))[0, 0, :3].numpy()
            try:
                env.end_effector_path(frame.to_world(jf.astype(np.float64)), goal[2], 120, height)
            except (Unreachable, InvalidStart) as e:
                i = next(k for k, g in enumerate(goals) if g is goal)
                raise PipelineError(
                    e.reason or "unreachable", f"goals[{i}]: {e.detail}", f"goals[{i}].position"
                ) from e
        return Prepared(frame, offsets, rot6d, root, goals, start, clearance)

    def _parse_goals(
        self, req: JobRequest, joints: tuple[str, ...]
    ) -> list[tuple[str, int, np.ndarray]]:
        """The request's goals as (joint, frame, world position), checked against the task
        table: key joints only, frames where the task's goals apply, climb's eight all there."""
        spec = TASKS[req.task]
        last = req.frames - 1
        goals = []
        for i, g in enumerate(req.goals):
            where = f"goals[{i}]"
            if g.joint not in joints:
                raise PipelineError(
                    "invalid_goal",
                    f"{where}: joint {g.joint!r} is not a key "
                    f"joint of {req.task} ({', '.join(joints)})",
                    f"{where}.joint",
                )
            f = last if g.frame is None else g.frame
            if spec.goal_frames == "first_and_last":
                if f not in (0, last):
                    raise PipelineError(
                        "invalid_goal",
                        f"{where}: a {req.task} goal applies at frame 0 or at the last frame "
                        f"({last}), not {f}",
                        f"{where}.frame",
                    )
            elif not 1 <= f <= last:
                raise PipelineError(
                    "invalid_goal",
                    f"{where}: frame {f} is outside 1..{last}",
                    f"{where}.frame",
                )
            pos = np.asarray(g.position, dtype=np.float64)
            if not np.all(np.isfinite(pos)):
                raise PipelineError(
                    "invalid_goal", f"{where}: position is not finite", f"{where}.position"
                )
            if any(j == g.joint and k == f for j, k, _ in goals):
                raise PipelineError(
                    "invalid_goal",
                    f"{where}: a second goal for {g.joint} at frame {f}",
                    f"{where}.frame",
                )
            goals.append((g.joint, f, pos))
        if req.task == "sit" and not any(j == "pelvis" for j, _, _ in goals):
            raise PipelineError(
                "missing_goals", "a sit needs a pelvis goal (the seat point)", "goals"
            )
        if spec.goal_frames == "first_and_last":
            have = {(j, f) for j, f, _ in goals}
            missing = [
                f"{j}@{f}" for f in (0, last) for j in spec.goal_joints if (j, f) not in have
            ]
            if missing:
                raise PipelineError(
                    "missing_goals",
                    f"a {req.task} needs every one of {', '.join(spec.goal_joints)} at frame 0 "
                    f"and at the last frame ({last}); missing: {', '.join(missing)}",
                    "goals",
                )
        return goals

    def _climb_start(
        self, env: Environment, req: JobRequest, offsets: np.ndarray, goals: list
    ) -> tuple[Frame, torch.Tensor, torch.Tensor, np.ndarray]:
        """The climb's start: the pose holding the four frame-0 goals (`models.climb_start`),
        as the canonical frame (origin on the floor under the pelvis, facing the pose's way)
        and the canonical start pose."""
        first = {j: p for j, f, p in goals if f == 0}
        holds = np.stack([first[j] for j in LIMBS])
        off_t = torch.as_tensor(offsets, dtype=torch.float32)
        res = solve_climb_start(
            self.climb_poses,
            off_t,
            holds,
            self._grip_penetration(env, holds, off_t),
            self._grip_push(env, holds, off_t),
        )
        _refuse_unheld(res.miss_m, req.body.height_m, "frame-0")
        if res.penetration_m > CLIMB_MAX_PENETRATION_M:
            raise PipelineError(
                "inside_obstacle",
                f"every pose holding the four frame-0 goals is {100 * res.penetration_m:.0f} cm "
                "inside the scene",
                "goals",
            )
        root_w = res.root.numpy().astype(np.float64)
        frame = Frame((float(root_w[0]), float(env.floor_y), float(root_w[2])), res.yaw)
        m = sixd_to_matrix(res.rot6d).clone()
        m[0] = yaw_matrix(torch.tensor(-res.yaw)) @ m[0]
        root_c = torch.from_numpy(frame.to_canonical(root_w)).float()
        return frame, matrix_to_6d(m), root_c, np.array(frame.origin)

    def _grip_penetration(self, env: Environment, holds: np.ndarray, offsets: torch.Tensor):
        """For the climb start's candidates: each one's deepest skinned-surface point inside
        the scene, the points within GRIP_RADIUS_M of a hold left out."""
        holds_t = torch.as_tensor(holds, dtype=torch.float32)

        def penetration(rot6d: torch.Tensor, root: torch.Tensor) -> torch.Tensor:
            with torch.no_grad():
                pts = self.body.skin_surface_points(self.samples, rot6d, root, offsets)
                d = env.sdf(pts)
                near = (pts[:, :, None] - holds_t).norm(dim=-1).min(-1).values < GRIP_RADIUS_M
                return (-d).clamp_min(0).masked_fill(near, 0.0).amax(-1)

        return penetration

    def _grip_push(self, env: Environment, holds: np.ndarray, offsets: torch.Tensor):
        """For the climb start's candidates: a root translation (P, 3) out of the scene: the
        mean of (margin - sdf) x the SDF's gradient over the skinned points closer than
        CLIMB_PUSH_MARGIN_M to it (grips excluded), at most CLIMB_PUSH_STEP_M long."""
        holds_t = torch.as_tensor(holds, dtype=torch.float32)

        def push(rot6d: torch.Tensor, root: torch.Tensor) -> torch.Tensor:
            with torch.no_grad():
                pts = self.body.skin_surface_points(self.samples, rot6d, root, offsets)
                near = (pts[:, :, None] - holds_t).norm(dim=-1).min(-1).values < GRIP_RADIUS_M
            p = pts.detach().requires_grad_(True)
            with torch.enable_grad():
                d = env.sdf(p)
                (grad,) = torch.autograd.grad(d.sum(), p)
            w = (CLIMB_PUSH_MARGIN_M - d.detach()).clamp_min(0).masked_fill(near, 0.0)
            w = torch.nan_to_num(w)
            n = torch.nn.functional.normalize(torch.nan_to_num(grad), dim=-1)
            count = (w > 0).sum(-1, keepdim=True).clamp_min(1)
            step = (w[..., None] * n).sum(1) / count
            length = step.norm(dim=-1, keepdim=True)
            return step * (length.clamp(max=CLIMB_PUSH_STEP_M) / length.clamp_min(1e-9))

        return push

    def _check_climb(
        self, env: Environment, req: JobRequest, offsets: np.ndarray, goals: list
    ) -> None:
        """The last-frame holds: one body must hold all four, and each limb must get there."""
        end = {j: p for j, f, p in goals if f > 0}
        first = {j: p for j, f, p in goals if f == 0}
        holds = np.stack([end[j] for j in LIMBS])
        off_t = torch.as_tensor(offsets, dtype=torch.float32)
        res = solve_climb_start(self.climb_poses, off_t, holds)
        _refuse_unheld(res.miss_m, req.body.height_m, "last-frame")
        seconds = (req.frames - 1) / FPS
        limit = CLIMB_LIMB_SPEED * seconds + CLIMB_LIMB_SLACK_M
        for j in LIMBS:
            moved = float(np.linalg.norm(end[j] - first[j]))
            if moved > limit:
                i = next(k for k, g in enumerate(goals) if g[0] == j and g[1] > 0)
                raise PipelineError(
                    "too_far",
                    f"goals[{i}]: {j} moves {moved:.2f} m between its holds; in {seconds:.1f} s "
                    f"a climber's limb gets about {limit:.1f} m (give more frames)",
                    f"goals[{i}].position",
                )
        pts = torch.as_tensor(np.stack([p for _, _, p in goals]), dtype=torch.float32)
        with torch.no_grad():
            depth = env.sdf(pts).numpy()
        for i, d in enumerate(depth):
            if d < -CLIMB_GOAL_DEPTH_M:
                raise PipelineError(
                    "inside_obstacle",
                    f"goals[{i}]: the goal is {100 * -float(d):.0f} cm inside the scene",
                    f"goals[{i}].position",
                )

    def _start_pose(
        self, req: JobRequest, offsets: np.ndarray
    ) -> tuple[torch.Tensor, torch.Tensor]:
        if req.start.pose_6d is not None:
            r = torch.tensor(req.start.pose_6d, dtype=torch.float32)
            if r.shape != (22, 6) or not torch.isfinite(r).all():
                raise PipelineError(
                    "invalid_start", "start.pose_6d must be 22 x 6 finite numbers", "start.pose_6d"
                )
        else:
            r = torch.tensor(self.start_pose["rotations_6d"], dtype=torch.float32)
        m = sixd_to_matrix(r)
        # face +Z in the canonical frame: remove the root's yaw
        fwd = m[0, :, 2]
        yaw = torch.atan2(fwd[0], fwd[2])
        m = m.clone()
        m[0] = yaw_matrix(-yaw) @ m[0]
        return matrix_to_6d(m), torch.tensor([0.0, self._sole_height(m, offsets)[0], 0.0])

    def _sole_height(
        self, rot: torch.Tensor, offsets: np.ndarray
    ) -> tuple[float, tuple[float, float, float, float]]:
        """For a pose (22, 3, 3) on this body: the root height that puts its lowest vertex on
        the floor, and each foot joint's height above its foot's sole (FEET order)."""
        off = torch.as_tensor(offsets, dtype=torch.float32)
        with torch.no_grad():
            verts, pos, _ = self.body.skin_with_joints(rot[None], torch.zeros(1, 3), off)
        verts, pos = verts[0], pos[0]
        clear = []
        for j in FEET:
            side = FEET.index(j) % 2
            ids = self._foot_vertices[side]
            clear.append(float(pos[j, 1] - verts[ids, 1].min()))
        return float(-verts[:, 1].min()), tuple(clear)  # type: ignore[return-value]

    @staticmethod
    def _ground_bound(
        joints: tuple[str, ...], prep: Prepared, guidance: GuidanceConfig
    ) -> tuple[int | None, float | None]:
        """The pelvis index among the key joints (None without one) and its highest canonical
        y: standing height (the start pose's, its lowest vertex on the floor) +
        `ground_rise_m` (None with the grounding term off)."""
        if "pelvis" not in joints:
            return None, None
        bound = float(prep.start_root[1]) + guidance.ground_rise_m
        return joints.index("pelvis"), bound if guidance.w_ground > 0 else None

    @staticmethod
    def _pelvis_min_y(
        joints: tuple[str, ...], goals: list[Goal], prep: Prepared, guidance: GuidanceConfig
    ) -> float:
        """The pelvis key joint's lowest canonical y: its standing height - `ground_drop_m`
        (a crouch), or lower where a pelvis goal is (a seat), 5 cm below that goal."""
        low = float(prep.start_root[1]) - guidance.ground_drop_m
        if "pelvis" in joints:
            k = joints.index("pelvis")
            seats = [float(g.position[1]) - 0.05 for g in goals if g.joint == k]
            low = min([low, *seats])
        return low

    @staticmethod
    def _projection(req: JobRequest, prep: Prepared) -> ProjectionConfig:
        """Stage 2's key-joint projection; a climber's feet are on holds, not on the floor: no
        floor support (the lower foot pulled down to the floor) and no foot lock."""
        climb = req.task == "climb"
        return ProjectionConfig(
            clearance=prep.sole_clearance,
            support=not climb,
            foot_lock=not climb,
            max_error_m=CLIMB_IK_STEP_M if climb else None,
        )

    @staticmethod
    def _sit_facing(joints: tuple[str, ...], goals: list[Goal], task: str):
        """Sit with both hands given: (pelvis, last frame, the facing direction xz) where the
        body's left hand is on its left: facing = up x (left - right), canonical."""
        if task != "sit" or "pelvis" not in joints:
            return None
        last = {joints[g.joint]: g for g in goals if g.frame == max(x.frame for x in goals)}
        if not {"pelvis", "left_wrist", "right_wrist"} <= set(last):
            return None
        d = np.asarray(last["left_wrist"].position) - np.asarray(last["right_wrist"].position)
        want = np.array([-d[2], d[0]])
        if np.linalg.norm(want) < 0.05:
            return None
        return joints.index("pelvis"), last["pelvis"].frame, want / np.linalg.norm(want)

    @staticmethod
    def _holds(joints: tuple[str, ...], task: str) -> dict:
        """Climb: the hands and the feet among the key joints (one of each stays on the
        scene in every frame, the hold term)."""
        if task != "climb":
            return {}
        return {
            "hold_hands": tuple(i for i, j in enumerate(joints) if j.endswith("wrist")),
            "hold_feet": tuple(i for i, j in enumerate(joints) if j.endswith("foot")),
        }

    @staticmethod
    def _support(joints: tuple[str, ...], prep: Prepared, guidance: GuidanceConfig) -> dict:
        """Without a pelvis key joint but with both toes (contact): the toes' indices and the
        lower one's highest canonical y (its standing height + `ground_rise_m`)."""
        toes = ("left_foot", "right_foot")
        if "pelvis" in joints or not set(toes) <= set(joints) or guidance.w_ground <= 0:
            return {}
        standing = max(prep.sole_clearance[2:])  # FEET order: ankles, then toes
        return {
            "feet": tuple(joints.index(t) for t in toes),
            "feet_max_y": standing + guidance.ground_rise_m,
        }

    def _start_key_features(self, rot6d, root, offsets, joints) -> torch.Tensor:
        pos, grot = fk(sixd_to_matrix(rot6d)[None], root[None], torch.as_tensor(offsets).float())
        return key_joint_features(pos, grot, joints)  # (1, K, 9)

    # ------------------------------------------------------------------ generation
    def generate(
        self,
        scene: Scene | Environment,
        req: JobRequest,
        progress: Callable[[ProgressEvent], None] | None = None,
        cancel: Callable[[], bool] | None = None,
        prepared: Prepared | None = None,
    ) -> GenerateResult:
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
        start_feats = self._start_key_features(prep.start_rot6d, prep.start_root, offsets, joints)[
            0
        ]  # (K, 9)
        goals = [
            Goal(joints.index(j), _to_stage1_frame(f, req.frames, n1), frame.to_canonical(p))
            for j, f, p in prep.goals
        ]
        guidance = opt.guidance.model_copy(update={"collision": opt.collision_guidance})
        objective = Objective(
            guidance,
            env,
            frame,
            s1.box_mlp,
            shape,
            start_feats,
            goals,
            *self._ground_bound(joints, prep, guidance),
            pelvis_min_y=self._pelvis_min_y(joints, goals, prep, guidance),
            reach_joints=tuple(sorted({g.joint for g in goals if "wrist" in joints[g.joint]})),
            reach_m=guidance.reach_horizontal_m * req.body.height_m / 1.70,
            **(self._support(joints, prep, guidance) if req.task != "climb" else {}),
            **self._holds(joints, req.task),
            facing=self._sit_facing(joints, goals, req.task),
        )
        hint = None
        gj = GOAL_JOINT.get(req.task)
        path_info: dict = {}
        if opt.path_feature and gj is not None:
            g_last = [g for g in goals if joints[g.joint] == gj]
            if g_last:
                k = joints.index(gj)
                cond = path_condition(
                    env,
                    frame,
                    start_feats[k, :3].numpy().astype(np.float64),
                    g_last[-1].position,
                    n1,
                    self.basis,
                    self.scene_config.bps_path_samples,
                    req.body.height_m,
                )
                hint = s1.model.hint(
                    torch.from_numpy(cond.path)[None], torch.from_numpy(cond.bps)[None]
                )
                path_info = {"path": frame.to_world(cond.path.astype(np.float64)).tolist()}
        n_draw = max(req.samples, opt.best_of)
        res1 = s1.sample(
            objective, n1, n_draw, opt.stage1_steps, opt.sampler, hint, req.seed, report("stage1")
        )
        keep = res1.order[: req.samples]
        kf = res1.features[keep]  # (S, n1, K, 9)
        kf = _resample_features(kf, req.frames)
        t_s1 = time.perf_counter() - t0
        if progress is not None:
            best = kf[0]
            preview = {
                j: frame.to_world(best[:, i, :3].numpy().astype(np.float64)).round(4).tolist()
                for i, j in enumerate(joints)
            }
            progress(ProgressEvent("stage1", opt.stage1_steps, opt.stage1_steps, preview))

        # ---- Stage 2
        t0 = time.perf_counter()
        full = torch.zeros(len(keep), req.frames, len(ALL_KEY_JOINTS), 9)
        mask = torch.zeros(len(ALL_KEY_JOINTS))
        for i, j in enumerate(joints):
            full[:, :, ALL_KEY_JOINTS.index(j)] = kf[:, :, i]
            mask[ALL_KEY_JOINTS.index(j)] = 1.0
        res2 = self.stage2.sample(
            shape,
            off_t,
            req.frames,
            full,
            mask,
            len(keep),
            opt.stage2_steps,
            opt.sampler,
            req.seed + 1,
            projection=self._projection(req, prep) if opt.projection else None,
            collision=BodyCollision(env, frame, self.body, self.samples)
            if opt.body_collision
            else None,
            start=(prep.start_rot6d, prep.start_root),
            progress=report("stage2"),
            smoothing=opt.smoothing_sigma,
            root_y_range=None
            if "pelvis" in joints or guidance.w_ground <= 0 or req.task == "climb"
            else (
                float(prep.start_root[1]) - guidance.ground_drop_m,
                float(prep.start_root[1]) + guidance.ground_rise_m,
            ),
            root_near_targets=CLIMB_ROOT_NEAR if req.task == "climb" else None,
        )
        rot6d, root = res2.rot6d, res2.root
        if opt.polish:
            rot6d, root = polish(rot6d, root, off_t, kf, joints)
        if opt.grounding and req.task != "climb":  # a climber's feet are on holds
            pins = [
                (j, f, tuple(frame.to_canonical(p)[[0, 2]].tolist()))
                for j, f, p in prep.goals
                if j in ("left_foot", "right_foot", "left_ankle", "right_ankle") and f > 0
            ]
            rot6d = ground_feet(self.body, rot6d, root, off_t, pins=pins)
        t_s2 = time.perf_counter() - t0

        # ---- metrics + JSON
        t0 = time.perf_counter()
        motions = []
        for s in range(len(keep)):
            motions.append(
                motion_json(
                    env,
                    frame,
                    self.body,
                    rot6d[s],
                    root[s],
                    off_t,
                    kf[s],
                    joints,
                    prep.goals,
                    req,
                    s,
                    self.versions,
                )
            )
            if progress is not None:
                progress(ProgressEvent("metrics", s + 1, len(keep)))
        t_m = time.perf_counter() - t0
        total = time.perf_counter() - t_all
        seconds = {
            "stage1": round(t_s1, 4),
            "stage2": round(t_s2, 4),
            "metrics": round(t_m, 4),
            "total": round(total, 4),
        }
        for m in motions:
            m["metrics"]["seconds"] = seconds
            m["suggestive_path"] = path_info.get("path")
        return GenerateResult(
            motions,
            seconds,
            {"stage1_report": {k: v[keep].tolist() for k, v in res1.report.items()}},
        )


def _refuse_unheld(miss_m: np.ndarray, height_m: float, which: str) -> None:
    """A climb's four holds (`which`: frame-0 | last-frame) that the best solved pose misses by
    more than CLIMB_MAX_MISS_M: no body of this height spans them."""
    worst = int(np.argmax(miss_m))
    if miss_m[worst] > CLIMB_MAX_MISS_M:
        raise PipelineError(
            "unreachable",
            f"no {height_m:.2f} m body holds the four {which} goals at once: the best pose "
            f"misses {LIMBS[worst]} by {100 * miss_m[worst]:.0f} cm",
            "goals",
        )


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
