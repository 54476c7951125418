"""A stand-in for `models.pipeline.Pipeline` with the same interface (`validate`, `generate`,
`tasks`, `versions`: a `jobs.runtime.MotionPipeline`), for client tests on machines without
trained checkpoints.

It makes a real, skinnable motion analytically (no learning): the body walks from the start to
a stand point in front of the goal while turning to face it, then swings its straight right
arm onto the goal (so the right wrist ends on it). Validation is the real pipeline's
request checks that need no model: start on the walkable floor, goal joints of the task,
frames in range, goals within walking reach. Select it with
`GOALMOTION_PIPELINE_LOADER=tests.clients.stub_pipeline:load`.
"""

from __future__ import annotations

import math
import time

import numpy as np
import torch

from models.body.model import load_body
from models.environment import SceneEnvironment
from models.kinematics import fk
from models.pipeline import GenerateResult, ProgressEvent
from models.request import FPS, JobCanceled, PipelineError
from models.retarget import swing_rotation
from models.rotations import axis_angle_to_matrix, matrix_to_6d
from models.scene.errors import SceneError
from models.settings import get_settings
from models.skeleton import JOINT_INDEX, JOINT_NAMES, PARENTS
from models.tasks import TASK_KEY_JOINTS
from models.validation import ARM_REACH_M, MAX_WALK_SPEED

RS, RE, RW = (JOINT_INDEX[n] for n in ("right_shoulder", "right_elbow", "right_wrist"))
LS, SP = JOINT_INDEX["left_shoulder"], JOINT_INDEX["spine1"]
ARMS_DOWN = {LS: np.array([0.0, 0.0, -1.2]), RS: np.array([0.0, 0.0, 1.2])}  # rad, about Z


def load(threads: int | None = None) -> StubPipeline:
    return StubPipeline()


def _smooth(t: np.ndarray) -> np.ndarray:
    return t * t * (3.0 - 2.0 * t)


class StubPipeline:
    def __init__(self) -> None:
        self.versions = {"stage1": {"reach": "stub"}, "stage2": "stub"}
        self.body = load_body(get_settings().body_dir)

    @property
    def tasks(self) -> list[str]:
        return ["reach"]

    def validate(self, scene, req):
        env = SceneEnvironment(scene)
        if req.task not in self.tasks:
            raise PipelineError(
                "task_unavailable",
                f"task {req.task!r} has no trained model yet; available: {', '.join(self.tasks)}",
                "task",
            )
        if req.start is None:
            raise PipelineError("invalid_start", f"task {req.task} needs a start", "start")
        try:
            start = np.asarray(env.validate_start(tuple(req.start.position)), dtype=np.float64)
        except SceneError as e:
            raise PipelineError(e.code, f"start: {e.detail}", "start.position") from e
        for i, g in enumerate(req.goals):
            if g.joint not in TASK_KEY_JOINTS[req.task]:
                raise PipelineError(
                    "invalid_goal",
                    f"goals[{i}]: joint {g.joint!r} is not a key joint of {req.task}",
                    f"goals[{i}].joint",
                )
            f = req.frames - 1 if g.frame is None else g.frame
            horiz = float(np.linalg.norm((np.asarray(g.position) - start)[[0, 2]]))
            limit = MAX_WALK_SPEED * f / FPS + ARM_REACH_M
            if horiz > limit:
                raise PipelineError(
                    "too_far",
                    f"goals[{i}]: the goal is {horiz:.2f} m from the "
                    f"start; in {f / FPS:.1f} s a person gets about "
                    f"{limit:.1f} m (give more frames)",
                    f"goals[{i}].position",
                )
        return env, start

    def generate(self, scene, req, progress=None, cancel=None) -> GenerateResult:
        t0 = time.perf_counter()
        _, start = self.validate(scene, req)
        n = req.frames
        offsets = self.body.offsets_for_height(req.body.height_m)
        off_t = torch.as_tensor(offsets)
        goal = np.asarray(req.goals[-1].position, dtype=np.float64)
        height = float(self.body.floor_height(off_t))
        arm = float(np.linalg.norm(offsets[RE]) + np.linalg.norm(offsets[RW]))

        # Stand point: in front of the goal, facing it, with the shoulder one arm from the goal.
        yaw0 = math.radians(req.start.facing_deg)
        to_goal = goal - start
        yaw1 = (
            math.atan2(to_goal[0], to_goal[2]) if np.hypot(to_goal[0], to_goal[2]) > 1e-3 else yaw0
        )
        fwd = np.array([math.sin(yaw1), 0.0, math.cos(yaw1)])
        yaw_m = axis_angle_to_matrix(torch.tensor([0.0, yaw1, 0.0], dtype=torch.float64))
        side = np.array([fwd[2], 0.0, -fwd[0]])  # the body's left
        eye = torch.eye(3, dtype=torch.float64).repeat(22, 1, 1)

        def pose(stand_xz: np.ndarray, lean: float) -> tuple[torch.Tensor, torch.Tensor]:
            rot = eye.clone()
            rot[0] = yaw_m
            rot[SP] = axis_angle_to_matrix(torch.tensor([lean, 0.0, 0.0], dtype=torch.float64))
            return rot, torch.as_tensor(stand_xz + np.array([0.0, height, 0.0]))

        # Lean forward (spine1) until the goal is within a straight arm's height range, then
        # step so that the shoulder is one arm from the goal.
        lean = 0.0
        for lean in np.radians(np.arange(0.0, 61.0, 5.0)):
            pos, _ = fk(*pose(start, lean), off_t)
            if abs(goal[1] - float(pos[RS, 1])) < 0.9 * arm:
                break
        stand = start.copy()
        for _ in range(10):
            pos, _ = fk(*pose(stand, lean), off_t)
            gap = goal - pos[RS].numpy()
            lateral = float(gap @ side)
            reach_h2 = max(0.95 * arm**2 - gap[1] ** 2, 0.0)
            want_f = math.sqrt(max(reach_h2 - lateral**2, 0.0))
            stand = stand + fwd * (float(gap @ fwd) - want_f)
        stand[1] = start[1]

        if progress is not None:
            for i in range(1, 5):
                progress(ProgressEvent("stage1", i, 4))
        t = np.arange(n) / max(n - 1, 1)
        walk = _smooth(np.clip(t / 0.6, 0.0, 1.0))
        swing = _smooth(np.clip((t - 0.35) / 0.6, 0.0, 1.0))
        roots = start[None] + walk[:, None] * (stand - start)[None] + [0.0, height, 0.0]
        dyaw = (yaw1 - yaw0 + math.pi) % (2 * math.pi) - math.pi
        yaws = yaw0 + _smooth(np.clip(t / 0.4, 0.0, 1.0)) * dyaw

        # Final arm rotation: swing the straight arm (rest: along -X) onto the goal.
        final_rot, _ = pose(stand, lean)
        pos, glob = fk(final_rot, torch.as_tensor(roots[-1]), off_t)
        direction = goal - pos[RS].numpy()
        bone = (glob[RS] @ off_t[RE]).numpy()
        world = swing_rotation(bone, direction)
        target = glob[PARENTS[RS]].numpy().T @ world @ glob[PARENTS[RS]].numpy()
        down = {j: axis_angle_to_matrix(torch.as_tensor(v)).numpy() for j, v in ARMS_DOWN.items()}
        delta = _rotvec(down[RS].T @ target)  # down -> target, interpolated by angle

        local_rot = eye.repeat(n, 1, 1, 1)
        for f in range(n):
            if cancel is not None and cancel():
                raise JobCanceled("canceled")
            local_rot[f, 0] = axis_angle_to_matrix(
                torch.tensor([0.0, yaws[f], 0.0], dtype=torch.float64)
            )
            local_rot[f, SP] = axis_angle_to_matrix(
                torch.tensor([lean * swing[f], 0.0, 0.0], dtype=torch.float64)
            )
            local_rot[f, LS] = torch.as_tensor(down[LS])
            local_rot[f, RS] = torch.as_tensor(down[RS]) @ axis_angle_to_matrix(
                torch.as_tensor(delta * swing[f])
            )
        positions, _ = fk(local_rot, torch.as_tensor(roots), off_t)
        positions = positions.numpy()
        key = {j: positions[:, JOINT_INDEX[j]].round(5).tolist() for j in TASK_KEY_JOINTS[req.task]}
        if progress is not None:
            progress(ProgressEvent("stage1", 4, 4, key))
            for i in range(1, 5):
                progress(ProgressEvent("stage2", i, 4))
            progress(ProgressEvent("metrics", 1, 1))
        dist = float(np.linalg.norm(positions[-1, RW] - goal))
        seconds = {
            "stage1": 0.0,
            "stage2": 0.0,
            "metrics": 0.0,
            "total": round(time.perf_counter() - t0, 4),
        }
        motion = {
            "fps": FPS,
            "joint_names": list(JOINT_NAMES),
            "parents": list(PARENTS),
            "frames": n,
            "positions": positions.round(5).tolist(),
            "rotations_6d": matrix_to_6d(local_rot).numpy().round(6).tolist(),
            "root_translation": roots.round(5).tolist(),
            "offsets": offsets.round(6).tolist(),
            "body": req.body.model_dump(),
            "goals": [
                {"joint": g.joint, "position": list(g.position), "frame": g.frame}
                for g in req.goals
            ],
            "key_joints": key,
            "metrics": {
                "dist_to_goal_m": [round(dist, 4)],
                "max_penetration_m": 0.0,
                "collision_frame_ratio": 0.0,
                "foot_skating_ratio": 0.0,
                "seconds": seconds,
            },
            "seed": req.seed,
            "sample": 0,
            "task": req.task,
            "model_versions": self.versions,
        }
        return GenerateResult([motion] * req.samples, seconds)


def _rotvec(m: np.ndarray) -> np.ndarray:
    angle = math.acos(max(-1.0, min(1.0, (np.trace(m) - 1.0) / 2.0)))
    if angle < 1e-9:
        return np.zeros(3)
    axis = np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])
    return axis / (2.0 * math.sin(angle)) * angle
