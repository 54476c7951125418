"""A stand-in pipeline for the queue-mechanics tests (cancel, retry, TTL, idempotency): the
real request model, errors and scene checks (start validation and the suggestive-path
reachability test of `models.scene`), but no networks: each "sampler step" sleeps
`GOALMOTION_STUB_STEP_S` seconds (default 0.005), so a test can make a job as long as it needs.
The real sampler is exercised by test_e2e_real.py and test_embedded.py.
"""

from __future__ import annotations

import os
import time
from typing import ClassVar

import numpy as np
from scipy.spatial.transform import Rotation

from models.environment import SceneEnvironment
from models.pipeline import GenerateResult, ProgressEvent
from models.request import JobCanceled, JobRequest, PipelineError
from models.scene.errors import InvalidStart, Unreachable
from models.skeleton import JOINT_NAMES, PARENTS, canonical_directions
from models.tasks import TASK_KEY_JOINTS


class StubPipeline:
    """A `jobs.runtime.MotionPipeline`."""

    tasks = ("reach",)
    versions: ClassVar[dict[str, str]] = {"stub": "1"}

    def validate(self, scene, req: JobRequest):
        env = SceneEnvironment(scene)
        if req.task not in self.tasks:
            raise PipelineError("task_unavailable", f"task {req.task!r} has no model", "task")
        if req.start is None:
            raise PipelineError("invalid_start", f"task {req.task} needs a start", "start")
        try:
            start = np.asarray(env.validate_start(tuple(req.start.position)))
        except InvalidStart as e:
            raise PipelineError(e.reason, f"start: {e.detail}", "start.position") from e
        for i, g in enumerate(req.goals):
            if g.joint not in TASK_KEY_JOINTS[req.task]:
                raise PipelineError(
                    "invalid_goal",
                    f"goals[{i}]: joint {g.joint!r} is not a key joint of {req.task}",
                    f"goals[{i}].joint",
                )
            try:
                env.end_effector_path(
                    start + np.array([0, 1.0, 0]), np.asarray(g.position), 120, req.body.height_m
                )
            except (Unreachable, InvalidStart) as e:
                raise PipelineError(
                    e.reason, f"goals[{i}]: {e.detail}", f"goals[{i}].position"
                ) from e
        return start

    def generate(self, scene, req: JobRequest, progress=None, cancel=None) -> GenerateResult:
        step_s = float(os.environ.get("GOALMOTION_STUB_STEP_S", "0.005"))
        start = self.validate(scene, req)
        t0 = time.perf_counter()
        seconds = {}
        for stage, n in (
            ("stage1", req.stage1_steps),
            ("stage2", req.options.stage2_steps),
        ):
            ts = time.perf_counter()
            for i in range(n):
                if cancel is not None and cancel():
                    raise JobCanceled("canceled")
                time.sleep(step_s)
                if progress is not None:
                    progress(ProgressEvent(stage, i + 1, n))
            if stage == "stage1" and progress is not None:
                progress(ProgressEvent("stage1", n, n, {"right_wrist": [list(start)]}))
            seconds[stage] = time.perf_counter() - ts
        motions = [_motion(req, start, s) for s in range(req.samples)]
        if progress is not None:
            progress(ProgressEvent("metrics", 1, 1))
        seconds["metrics"] = 0.0
        seconds["total"] = time.perf_counter() - t0
        return GenerateResult(motions, seconds)


def _motion(req: JobRequest, start: np.ndarray, sample: int) -> dict:
    """A small sway of every joint about a standing pose, self-consistent: `positions` are the
    forward kinematics of `rotations_6d`, `root_translation` and `offsets` (as in the real
    pipeline's motion JSON), so the exports (BVH, glTF, npz) can be checked against them."""
    n = req.frames
    offsets = (canonical_directions() * 0.1).round(4)
    t = np.arange(n)[:, None, None] / 30.0
    phase = np.arange(22)[None, :, None] + np.array([0.0, 1.0, 2.0])
    rotvec = 0.3 * np.sin(2.0 * t + phase + sample)  # (n, 22, 3)
    local = Rotation.from_rotvec(rotvec.reshape(-1, 3)).as_matrix().reshape(n, 22, 3, 3)
    root = np.zeros((n, 3)) + start
    root[:, 1] += 0.9
    glob_r = np.zeros_like(local)
    pos = np.zeros((n, 22, 3))
    for j, p in enumerate(PARENTS):
        if p < 0:
            glob_r[:, j], pos[:, j] = local[:, j], root
        else:
            glob_r[:, j] = glob_r[:, p] @ local[:, j]
            pos[:, j] = pos[:, p] + glob_r[:, p] @ offsets[j]
    rot6d = local[..., :, :2].transpose(0, 1, 3, 2).reshape(n, 22, 6)
    goal = req.goals[-1]
    return {
        "fps": 30,
        "joint_names": list(JOINT_NAMES),
        "parents": list(PARENTS),
        "frames": n,
        "positions": pos.round(6).tolist(),
        "rotations_6d": rot6d.tolist(),
        "root_translation": root.round(6).tolist(),
        "offsets": offsets.tolist(),
        "body": req.body.model_dump(mode="json"),
        "goals": [
            {**g.model_dump(mode="json"), "frame": n - 1 if g.frame is None else g.frame}
            for g in req.goals
        ],
        "key_joints": {goal.joint: pos[:, 21].round(4).tolist()},
        "metrics": {
            "dist_to_goal_m": [0.01 * (sample + 1)],
            "max_penetration_m": 0.0,
            "collision_frame_ratio": 0.0,
            "grid_max_penetration_m": 0.0,
            "below_floor_m": 0.0,
            "unsupported_frame_ratio": 0.0,
            "max_hover_m": 0.0,
            "start_sole_m": 0.0,
            "grounded": True,
            "foot_skating_ratio": 0.0,
            "seconds": {},
            "warnings": [],
        },
        "seed": req.seed + sample,
        "sample": sample,
        "task": req.task,
        "model_versions": dict(StubPipeline.versions),
    }


def load(threads: int | None = None) -> StubPipeline:
    return StubPipeline()
