"""Job validation without torch: every check a request passes before it is queued, and the
start it describes (`Prepared`). The API process validates with `Validator` and never imports
torch; the pipeline validates with the same object (`Pipeline.validate`) and adds what needs
its models: a climb's start pose, solved from the four frame-0 holds over the pose library.

Checks: the task has a trained model; the body's segment scales; the goals against the task
table (key joints, frames, climb's eight); the start on the walkable floor; each goal within a
walk of the start in the time given; the goal joint's suggestive path (A*) exists from where
that joint starts; a climb's limbs get from hold to hold in time and no hold lies deep inside
the scene. Each refusal is a `PipelineError` with a reason and the request field.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from models import posing
from models.body.mesh import BodyMesh, foot_vertex_ids, load_body_mesh
from models.frame import Frame
from models.request import FPS, JobRequest, PipelineError
from models.scene.errors import InvalidStart, SceneError, Unreachable
from models.settings import ModelSettings, get_settings
from models.skeleton import FEET, FLOOR_CLEARANCE_M, JOINT_INDEX
from models.startpose import START_POSE_PATH, load_start_pose
from models.tasks import GOAL_JOINT, TASK_KEY_JOINTS, TASKS, stage1_checkpoint

MAX_WALK_SPEED = 1.5  # m/s: a goal farther than this x duration + arm reach is refused
ARM_REACH_M = 0.9
CLIMB_LIMB_SPEED = 1.0  # m/s: a limb moving farther than this x duration + slack is refused
CLIMB_LIMB_SLACK_M = 0.3
CLIMB_GOAL_DEPTH_M = 0.05  # a hold goal deeper than this inside the scene is refused

Goals = list[tuple[str, int, np.ndarray]]  # joint, frame (request timeline), world position


class Queryable(Protocol):
    """What validation asks of a scene (a `models.scene.Scene` or an `Environment`)."""

    def validate_start(self, position) -> np.ndarray: ...

    def end_effector_path(self, start, goal, n_frames: int, body_height_m: float = 1.70): ...

    def sdf_numpy(self, points: np.ndarray) -> np.ndarray: ...


@dataclass
class Prepared:
    """A validated request's start: canonical frame, body, start pose and goals."""

    frame: Frame
    offsets: np.ndarray  # (22, 3)
    start_rot6d: np.ndarray  # (22, 6) canonical
    start_root: np.ndarray  # (3,) canonical
    goals: Goals
    start_world: np.ndarray
    sole_clearance: tuple[float, float, float, float] = FLOOR_CLEARANCE_M  # FEET, this body


class Validator:
    """`Validator.load()` (the body mesh, the start pose, which tasks have checkpoints), then
    `validate(scene, request)` per job."""

    def __init__(self, body: BodyMesh, start_pose: dict, tasks: Sequence[str]) -> None:
        self.body = body
        self.start_pose = start_pose
        self._tasks = sorted(tasks)
        self._foot_vertices = foot_vertex_ids(body)

    @classmethod
    def load(
        cls,
        settings: ModelSettings | None = None,
        threads: int | None = None,  # a loader's signature; nothing here uses torch
        checkpoint_dir: Path | None = None,
    ) -> Validator:
        s = settings or get_settings()
        folder = checkpoint_dir or s.checkpoint_dir
        tasks = [t for t in TASK_KEY_JOINTS if stage1_checkpoint(t, folder).exists()]
        pose = load_start_pose(folder / START_POSE_PATH.name)
        return cls(load_body_mesh(s.body_dir), pose, tasks)

    @property
    def tasks(self) -> list[str]:
        return self._tasks

    # ------------------------------------------------------------------ the checks
    def validate(self, scene: Queryable, req: JobRequest) -> Prepared | None:
        """The request's start (`Prepared`), or a `PipelineError`. A climb gets every check
        but its start pose (None: the pipeline solves it from the frame-0 holds)."""
        if req.task not in self._tasks:
            raise PipelineError(
                "task_unavailable",
                f"task {req.task!r} has no trained model yet; available: {', '.join(self.tasks)}",
                "task",
            )
        offsets = self.offsets(req)
        goals = self.parse_goals(req)
        if req.task == "climb":
            if req.start is not None:
                raise PipelineError(
                    "invalid_start",
                    "a climb starts on its frame-0 holds: its start pose is solved from the "
                    "frame-0 goals; leave start out",
                    "start",
                )
            self._check_climb_holds(scene, req, goals)
            return None
        if req.start is None:
            raise PipelineError("invalid_start", f"task {req.task} needs a start", "start")
        try:
            start = np.asarray(scene.validate_start(tuple(req.start.position)), dtype=np.float64)
        except SceneError as e:
            raise PipelineError(
                getattr(e, "reason", e.code) or e.code, f"start: {e.detail}", "start.position"
            ) from e
        frame = Frame(
            (float(start[0]), float(start[1]), float(start[2])), math.radians(req.start.facing_deg)
        )
        rot6d, root = self.start_pose_of(req, offsets)
        clearance = self.sole_height(posing.sixd_to_matrix(rot6d), offsets)[1]
        for i, (_, f, pos) in enumerate(goals):
            horiz = float(np.linalg.norm((pos - start)[[0, 2]]))
            limit = MAX_WALK_SPEED * f / FPS + ARM_REACH_M
            if horiz > limit:
                raise PipelineError(
                    "too_far",
                    f"goals[{i}]: the goal is {horiz:.2f} m from the start; in {f / FPS:.1f} s "
                    f"a person gets about {limit:.1f} m (give more frames)",
                    f"goals[{i}].position",
                )
        # the suggestive path of the task's goal joint is the reachability check; a task
        # without one (contact) checks every goal from its joint's start position
        gj = GOAL_JOINT.get(req.task)
        last = [g for g in goals if g[0] == gj]
        joints_at = posing.fk(posing.sixd_to_matrix(rot6d), root, offsets)[0]
        for goal in last[-1:] if gj is not None else goals:
            joint_c = joints_at[JOINT_INDEX[goal[0]]]
            try:
                scene.end_effector_path(frame.to_world(joint_c), goal[2], 120, req.body.height_m)
            except (Unreachable, InvalidStart) as e:
                i = next(k for k, g in enumerate(goals) if g is goal)
                raise PipelineError(
                    e.reason or "unreachable", f"goals[{i}]: {e.detail}", f"goals[{i}].position"
                ) from e
        return Prepared(frame, offsets, rot6d, root, goals, start, clearance)

    def offsets(self, req: JobRequest) -> np.ndarray:
        """(22, 3) rest offsets of the requested body."""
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
        return offsets

    def parse_goals(self, req: JobRequest) -> Goals:
        """The request's goals as (joint, frame, world position), checked against the task
        table: key joints only, frames where the task's goals apply, climb's eight all there."""
        spec, joints = TASKS[req.task], TASK_KEY_JOINTS[req.task]
        last = req.frames - 1
        goals: Goals = []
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

    def _check_climb_holds(self, scene: Queryable, req: JobRequest, goals: Goals) -> None:
        """Each limb gets from its frame-0 hold to its last one in time; no hold is deep
        inside the scene (whether one body holds all four is the pipeline's check)."""
        end = {j: p for j, f, p in goals if f > 0}
        first = {j: p for j, f, p in goals if f == 0}
        seconds = (req.frames - 1) / FPS
        limit = CLIMB_LIMB_SPEED * seconds + CLIMB_LIMB_SLACK_M
        for j in TASKS["climb"].goal_joints:  # the four limbs
            moved = float(np.linalg.norm(end[j] - first[j]))
            if moved > limit:
                i = next(k for k, g in enumerate(goals) if g[0] == j and g[1] > 0)
                raise PipelineError(
                    "too_far",
                    f"goals[{i}]: {j} moves {moved:.2f} m between its holds; in {seconds:.1f} s "
                    f"a climber's limb gets about {limit:.1f} m (give more frames)",
                    f"goals[{i}].position",
                )
        depth = scene.sdf_numpy(np.stack([p for _, _, p in goals]))
        for i, d in enumerate(depth):
            if d < -CLIMB_GOAL_DEPTH_M:
                raise PipelineError(
                    "inside_obstacle",
                    f"goals[{i}]: the goal is {100 * -float(d):.0f} cm inside the scene",
                    f"goals[{i}].position",
                )

    # ------------------------------------------------------------------ the start pose
    def start_pose_of(self, req: JobRequest, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The start pose (22, 6) facing +Z (its root's yaw removed) and its root (3,): on
        the floor, its lowest vertex at y = 0."""
        assert req.start is not None
        if req.start.pose_6d is not None:
            r = np.asarray(req.start.pose_6d, dtype=np.float64)
            if r.shape != (22, 6) or not np.isfinite(r).all():
                raise PipelineError(
                    "invalid_start", "start.pose_6d must be 22 x 6 finite numbers", "start.pose_6d"
                )
        else:
            r = np.asarray(self.start_pose["rotations_6d"], dtype=np.float64)
        m = posing.sixd_to_matrix(r)
        fwd = m[0, :, 2]
        m[0] = posing.yaw_matrix(-math.atan2(fwd[0], fwd[2])) @ m[0]
        return posing.matrix_to_6d(m), np.array([0.0, self.sole_height(m, offsets)[0], 0.0])

    def sole_height(
        self, rot: np.ndarray, offsets: np.ndarray
    ) -> tuple[float, tuple[float, float, float, float]]:
        """For a pose (22, 3, 3) on this body: the root height that puts its lowest vertex on
        the floor, and each foot joint's height above its foot's sole (FEET order)."""
        verts, pos = self.body.pose_np(rot, np.zeros(3), offsets)
        clear = []
        for j in FEET:
            ids = self._foot_vertices[FEET.index(j) % 2]
            clear.append(float(pos[j, 1] - verts[ids, 1].min()))
        return float(-verts[:, 1].min()), tuple(clear)  # type: ignore[return-value]
