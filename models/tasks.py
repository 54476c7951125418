"""The task table (shared/DESIGN.md): for every task its key joints, the joints a request may
put goals on, and when its goals apply. One table for the pipeline, the episodes, the service's
validation and the clients (`GET /v1/tasks`). Importable without torch.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from models.skeleton import LIMBS

GoalFrames = Literal["last", "first_and_last", "any"]


@dataclass(frozen=True)
class TaskSpec:
    name: str
    key_joints: tuple[str, ...]  # Stage 1's key joints, in feature order
    goal_joints: tuple[str, ...]  # joints a goal may name
    goal_frames: GoalFrames  # when the task's goals apply
    path_joint: str | None  # the joint whose suggestive path (A*) conditions Stage 1
    summary: str
    # Stage 1's DDIM steps when a request does not say (`options.stage1_steps`): the fewest
    # that kept the task's benchmark (docs/performance.md): reach loses nothing at 6 (70 real
    # episodes: success 98.6 vs 97.1 % at 8, collision frames 0.02 vs 0.04 %; 80 clutter
    # episodes: 80.0 % both, FID 71.9 vs 71.5), but at 5 and 4 it succeeds less often on the
    # real scenes (94.3 %) and collides more at 4 (0.27 %); sit loses nothing at 8; at 8
    # contact misses more goals (goals within 10 cm 0.63 vs 0.83 at 15) and climb moves less
    # smoothly (joint acceleration 26.4 vs 23.1 m/s^2, the same success)
    stage1_steps: int = 15
    # Stage 2's collision push: Adam steps on each guided denoising step before the last
    # (`CollisionConfig.iters`; the last step's push keeps its own 24). Reach loses nothing at 3
    # (70 real episodes: success 98.6 vs 97.1 % at 6, collision frames 0.02 vs 0.07 %; 80
    # clutter episodes: 81.2 % both, FID 70.25 vs 70.83; Stage 2 0.94x / 0.93x), nor sit
    # (`bench sit`: 8 of 12 episodes meet the targets at both, the pelvis 1.7 vs 1.9 cm from
    # its goal on the chair and the stool); at 3 contact misses more goals (within 10 cm 0.80
    # vs 0.87 of 30 episodes) and a climb left a limb 30 cm off its hold (the four limbs are
    # kept on their holds by these pushes' tracking term): docs/performance.md
    collision_iters: int = 6

    def as_dict(self) -> dict:
        return {
            "name": self.name,
            "key_joints": list(self.key_joints),
            "goal_joints": list(self.goal_joints),
            "goal_frames": self.goal_frames,
            "path_joint": self.path_joint,
            "summary": self.summary,
            "stage1_steps": self.stage1_steps,
        }


TASKS: dict[str, TaskSpec] = {
    "reach": TaskSpec(
        "reach",
        ("pelvis", "right_wrist"),
        ("right_wrist",),
        "last",
        "right_wrist",
        "Walk to and put the right hand on a point.",
        stage1_steps=6,
        collision_iters=3,
    ),
    "climb": TaskSpec(
        "climb",
        LIMBS,
        LIMBS,
        "first_and_last",
        None,
        "Both hands and both feet on holds at the first and the last frame.",
    ),
    "contact": TaskSpec(
        "contact",
        LIMBS,
        LIMBS,
        "any",
        None,
        "Hands and feet on given points at given frames.",
    ),
    "sit": TaskSpec(
        "sit",
        ("pelvis", "left_wrist", "right_wrist"),
        ("pelvis", "left_wrist", "right_wrist"),
        "last",
        None,
        "Pelvis on a seat point, hands on given points, at the last frame.",
        stage1_steps=8,
        collision_iters=3,
    ),
}

TaskName = Literal["reach", "climb", "contact", "sit"]
TASK_KEY_JOINTS: dict[str, tuple[str, ...]] = {n: t.key_joints for n, t in TASKS.items()}
# the joint whose last-frame goal defines a task's main goal (reachability, ranking, episodes)
GOAL_JOINT: dict[str, str] = {n: t.path_joint for n, t in TASKS.items() if t.path_joint}
# the union of every task's key joints: Stage 2's conditioning channels, in this order
ALL_KEY_JOINTS: tuple[str, ...] = ("pelvis", "left_wrist", "right_wrist", "left_foot", "right_foot")


def stage1_checkpoint(task: str, folder: Path) -> Path:
    """Where a task's trained Stage 1 model lives (`goalmotion train stage1 --task T`)."""
    return folder / f"stage1_{task}.pt"


def stage1_distilled_checkpoints(task: str, folder: Path) -> dict[int, Path]:
    """A task's Stage 1 models distilled for a K-step DDIM grid, by K
    (`goalmotion train stage1-distill --task T --student-steps K`)."""
    out = {}
    for path in folder.glob(f"stage1_{task}_ddim*.pt"):
        k = path.stem.rsplit("_ddim", 1)[1]
        if k.isdigit():
            out[int(k)] = path
    return dict(sorted(out.items()))


def available_tasks(folder: Path) -> set[str]:
    """The tasks with a trained Stage 1 model in `folder` (the others are refused)."""
    return {n for n in TASKS if stage1_checkpoint(n, folder).exists()}
