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
from models.environment import Environment, Frame, SceneEnvironment
from models.kinematics import fk
from models.motion_json import motion_json
from models.polish import polish
from models.request import GuidanceConfig, JobCanceled, JobRequest, PipelineError
from models.rotations import matrix_to_6d, sixd_to_matrix, yaw_matrix
from models.scene.config import SceneConfig
from models.scene.scene import Scene
from models.settings import ModelSettings, get_settings
from models.skeleton import LIMBS, shape_vector
from models.stage1.checkpoint import load_stage1, stage1_path
from models.stage1.guidance import Goal, Objective
from models.stage1.keyjoints import key_joint_features
from models.stage1.pathfeatures import path_condition, scene_basis
from models.stage1.sampler import Stage1Sampler
from models.stage2.checkpoint import load_stage2, stage2_path
from models.stage2.collision import BodyCollision, CollisionConfig
from models.stage2.grounding import ground_feet
from models.stage2.projection import ProjectionConfig
from models.stage2.sampler import Stage2Sampler
from models.startpose import START_POSE_PATH, load_start_pose
from models.tasks import (
    ALL_KEY_JOINTS,
    GOAL_JOINT,
    TASK_KEY_JOINTS,
    TASKS,
    stage1_distilled_checkpoints,
)
from models.validation import Prepared, Validator

CLIMB_PUSH_MARGIN_M, CLIMB_PUSH_STEP_M = 0.03, 0.06  # the climb start's push out of the scene
# a climber's pelvis within 0.6 m (horizontally) of its hands' and feet's centroid and between
# the lowest limb + 5 cm and the highest + 30 cm (captured climbs: 99 % within 0.56 m, 99 %
# above the lowest limb + 13 cm, never more than 26 cm above the highest)
CLIMB_ROOT_NEAR = (0.6, 0.05, 0.30)
CLIMB_IK_STEP_M = 0.10  # Stage 2's projection: a climb's IK steps at most this far per iteration


class LazyStage1(Mapping):
    """task -> Stage1Sampler (the task's model, any steps), each checkpoint loaded on its
    task's first use (a worker that serves reaches does not pay for the other tasks' models at
    start-up); thread-safe. `for_steps` gives a model distilled for the asked DDIM steps where
    one is installed (`models/stage1/distill.py`)."""

    def __init__(
        self, paths: dict[str, Path], distilled: dict[str, dict[int, Path]] | None = None
    ) -> None:
        self._paths = paths
        self._distilled = distilled or {}
        self._loaded: dict[Path, Stage1Sampler] = {}
        self._lock = threading.Lock()

    def _load(self, path: Path) -> Stage1Sampler:
        if path not in self._loaded:
            with self._lock:
                if path not in self._loaded:
                    model, box = load_stage1(path)
                    self._loaded[path] = Stage1Sampler(model, box)
        return self._loaded[path]

    def __getitem__(self, task: str) -> Stage1Sampler:
        return self._load(self._paths[task])

    def for_steps(self, task: str, steps: int, kind: str, distilled: bool = False) -> Stage1Sampler:
        """The sampler for `steps` of `kind`: the distilled model for that DDIM grid if there
        is one (and `distilled`), else the task's model."""
        ok = distilled and kind == "ddim"
        student = self._distilled.get(task, {}).get(steps) if ok else None
        return self._load(student) if student is not None else self[task]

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
        self.scene_config = scene_config
        self.basis = scene_basis(scene_config)
        self.samples = body.sample_surface_points(1024, seed=3)
        self.validator = Validator(body, start_pose, list(stage1))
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
        distilled = {t: stage1_distilled_checkpoints(t, folder) for t in paths}
        stage1 = LazyStage1(paths, distilled)
        versions = {t: _card_version(p) for t, p in paths.items()}
        for t, students in distilled.items():
            versions |= {f"{t}_ddim{k}": _card_version(p) for k, p in students.items()}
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
        """The validator's checks (`models.validation`, what the API runs too); a climb's start
        pose is solved here from its frame-0 holds, after one body is found to hold the
        last-frame four."""
        env = scene if isinstance(scene, Environment) else SceneEnvironment(scene)
        prep = self.validator.validate(env, req)
        if prep is not None:
            return prep
        offsets, goals = self.validator.offsets(req), self.validator.parse_goals(req)
        self._check_climb(req, offsets, goals)
        frame, rot6d, root, start = self._climb_start(env, req, offsets, goals)
        clearance = self.validator.sole_height(sixd_to_matrix(rot6d).double().numpy(), offsets)[1]
        return Prepared(
            frame, offsets, rot6d.double().numpy(), root.double().numpy(), goals, start, clearance
        )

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

    def _check_climb(self, req: JobRequest, offsets: np.ndarray, goals: list) -> None:
        """The last-frame holds: one body must hold all four."""
        end = {j: p for j, f, p in goals if f > 0}
        holds = np.stack([end[j] for j in LIMBS])
        off_t = torch.as_tensor(offsets, dtype=torch.float32)
        res = solve_climb_start(self.climb_poses, off_t, holds)
        _refuse_unheld(res.miss_m, req.body.height_m, "last-frame")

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
        steps1 = req.stage1_steps
        s1: Stage1Sampler = self.stage1.for_steps(req.task, steps1, opt.sampler, opt.distilled)
        k = s1.model.config.sampling_steps
        made_by = f"{req.task}_ddim{k}" if k else req.task  # the checkpoints of this motion
        versions = {
            "stage1": {req.task: self.versions.get("stage1", {}).get(made_by)},
            "stage2": self.versions.get("stage2"),
        }
        joints = s1.model.config.joints
        n1 = s1.model.config.frames
        frame, offsets = prep.frame, prep.offsets
        start_rot6d = torch.as_tensor(prep.start_rot6d, dtype=torch.float32)
        start_root = torch.as_tensor(prep.start_root, dtype=torch.float32)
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
        start_feats = self._start_key_features(start_rot6d, start_root, offsets, joints)[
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
            objective, n1, n_draw, steps1, opt.sampler, hint, req.seed, report("stage1")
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
            progress(ProgressEvent("stage1", steps1, steps1, preview))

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
            opt.stage2_sampler or opt.sampler,
            req.seed + 1,
            projection=self._projection(req, prep) if opt.projection else None,
            collision=BodyCollision(
                env,
                frame,
                self.body,
                self.samples,
                CollisionConfig(iters=TASKS[req.task].collision_iters),
            )
            if opt.body_collision
            else None,
            start=(start_rot6d, start_root),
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
                    versions,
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
